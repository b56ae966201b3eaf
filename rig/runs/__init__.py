"""Runs of a scenario (DESIGN §5): the SIL loop (``hil sim``), the processes of a HIL run
(``hil run``) and the merge of their records into one per-tick trace, the evaluation into
``metrics.json`` with the metrics the expectations bound, the plots and ``report.html``, the run
folder, and the pipelines that tie them together.

May import controller, emulator, protocol, rig.config, rig.defaults and rig.scenario (what a
run is made of), rig.under_test (the controller under test), rig.link (the delay line the SIL
shares with the gateway) and rig.records; not the CLI.
"""
