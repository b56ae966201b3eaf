"""JUnit XML of a run (``hil run --junit FILE``, ``hil sim --junit FILE``) for CI tools.

One ``<testcase>`` per expectation of the run's ``metrics.json`` body, named ``<metric> <op>
<bound>`` in class ``flexhil.<scenario>.<mode>``; a failing one carries a ``<failure>`` with the
metric, its value and its bound (or why it was not computed). A run cut short adds one testcase
with an ``<error>`` naming the reason (and, when an exception cut it, the log of its traceback)
and the moves it left unscored. Written for every outcome.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

from rig.records.html import REPORT

RUN_CASE = "run completes"
"""Name of the testcase that stands for the run itself (an error when it was cut short)."""


def write(path: Path, body: dict[str, Any], folder: Path) -> Path:
    """Write the JUnit XML of the run ``body`` (its metrics.json) whose folder is ``folder``."""
    ET.ElementTree(document(body, folder)).write(path, encoding="utf-8", xml_declaration=True)
    return path


def document(body: dict[str, Any], folder: Path) -> ET.Element:
    """``<testsuites>`` holding one ``<testsuite>``: the run's expectations and, when it was cut
    short, the run's error."""
    classname = f"flexhil.{body['scenario']}.{body.get('mode', '')}"
    cases = [_expectation(x, classname) for x in body.get("expectations", [])]
    if body.get("cut_short"):
        cases.append(_cut_short(body, classname, folder))
    failures = sum(c.find("failure") is not None for c in cases)
    errors = sum(c.find("error") is not None for c in cases)
    skipped = sum(c.find("skipped") is not None for c in cases)
    counts = {"tests": str(len(cases)), "failures": str(failures), "errors": str(errors),
              "skipped": str(skipped)}
    root = ET.Element("testsuites", {"name": "flexhil", **counts})
    suite = ET.SubElement(root, "testsuite", {"name": classname, **counts})
    props = ET.SubElement(suite, "properties")
    for name, value in (("run_folder", folder), ("report", folder / REPORT)):
        ET.SubElement(props, "property", {"name": name, "value": str(value)})
    suite.extend(cases)
    unscored = _unscored(body)
    if unscored:
        ET.SubElement(suite, "system-out").text = unscored
    return root


def case_name(x: dict[str, Any]) -> str:
    return f"{x['metric']} {x['op']} {x['bound']:g}"


def _expectation(x: dict[str, Any], classname: str) -> ET.Element:
    case = ET.Element("testcase", {"classname": classname, "name": case_name(x)})
    if x.get("skipped"):
        ET.SubElement(case, "skipped", {"message": x["skipped"]})
    elif not x["ok"]:
        value = x["value"]
        expected = f"expected {x['op']} {x['bound']:g}"
        if value is None or (isinstance(value, float) and math.isnan(value)):
            why = x.get("why", "not computed")
            message = f"{x['metric']} has no value ({expected}): {why}"
        else:
            message = f"{x['metric']} = {value:.6g}, {expected}"
            why = message
        failure = ET.SubElement(case, "failure", {"message": message,
                                                  "type": "ExpectationFailed"})
        failure.text = why
    return case


def _cut_short(body: dict[str, Any], classname: str, folder: Path) -> ET.Element:
    case = ET.Element("testcase", {"classname": classname, "name": RUN_CASE})
    reason = body.get("reason") or "cut short"
    error = ET.SubElement(case, "error", {"message": f"run cut short: {reason}",
                                          "type": "RunIncomplete"})
    log = f"traceback in {folder / body['error_log']}" if body.get("error_log") else ""
    error.text = "\n".join(filter(None, [f"run cut short: {reason}", log, _unscored(body)]))
    return case


def _unscored(body: dict[str, Any]) -> str:
    """The moves the run did not score, one line each ("" when it scored every move)."""
    return "\n".join(f"move at {m['start_s']:g} s to {m['target_rad']:g} rad not scored: "
                     f"{m['why']}" for m in body.get("incomplete_moves", []))
