"""Every file a run reads or writes, one module per format, each with its reader and writer (as
python-can's ``can/io``): the processes' per-tick CSVs (``tickcsv``: truth.csv, controller-N.csv),
the run's trace (``trace``: trace.csv), its JSON documents (``jsondoc``: metrics.json, run.json,
the processes' summaries), the rig bus log (``buslog``: any python-can log format), its text
logs (``logs``: logs/evaluate.log, the traceback of an evaluation that raised), its report's
pieces (``html``: report.html) and the recorded traces ``hil identify`` reads (``samples``).
The row types are the processes' own (emulator.truth.TruthRow, controller.node.StepRow).

May import protocol and emulator (to read a bus log as the drive applied it); nothing else of rig.
"""
