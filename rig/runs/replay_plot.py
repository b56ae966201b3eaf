"""The figure of a divergent ``hil replay`` (rig.runs.replay): both set point series θm* [rad]
against the rig time they were due at [s], and their difference."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from protocol.timing import TS_S

if TYPE_CHECKING:
    from rig.runs.replay import Compared

FORMATS = (".png", ".svg", ".pdf")


def plot_replay(path: Path, out: Compared, title: str, first: int | None) -> Path:
    """Replayed and recorded set points over their due time, and replayed − recorded; the first
    divergent one (index ``first``) marked. matplotlib (0.8 s) loads only for a divergence."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.array(out.due) * TS_S
    replayed, recorded = np.array(out.replayed), np.array(out.recorded)
    fig, (top, bottom) = plt.subplots(2, 1, sharex=True, figsize=(10, 6))
    top.plot(t, recorded, color="0.3", lw=1.6, label="recorded (bus log)")
    top.plot(t, replayed, color="tab:red", lw=0.8, label="replayed")
    top.set_ylabel("θm* [rad]")
    top.legend(loc="best")
    top.set_title(title, fontsize=10)
    bottom.plot(t, replayed - recorded, color="tab:red", lw=0.8)
    bottom.set_ylabel("replayed − recorded [rad]")
    bottom.set_xlabel("due time [s of rig time]")
    if first is not None:
        for ax in (top, bottom):
            ax.axvline(t[first], color="tab:blue", ls=":", lw=1, label="first divergence")
        bottom.legend(loc="best")
    for ax in (top, bottom):
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
