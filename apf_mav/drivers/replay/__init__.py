"""The log driver: a flight log in, the guidance decisions and pictures out (``apf-mav replay``).

Replay reconstructs the state series the guidance core consumes from a log and runs the same
:class:`~apf_mav.core.guidance.Guidance` over it, open loop, beside the command the log holds:

* :mod:`.tlog`: MAVLink telemetry logs (ours from ``fly``/``sitl``, a ground station's, ArduPilot's
  or PX4's tools'), through the bridge's own :class:`~apf_mav.drivers.observer.Observer`;
* :mod:`.dataflash`: ArduPilot DataFlash ``.bin`` logs;
* :mod:`.ulog`: PX4 ULogs (``.ulg``, through pyulog);
* :mod:`.setup`: options, the first look at a log, the guidance it runs; :mod:`.outputs`:
  ``replay.csv`` (:data:`COLUMNS`), ``summary.json``, the figures; :mod:`.cli`: the command.

Missions: ``--mission log`` takes the mission from the log (MISSION_ITEM_INT / MISSION_ITEM seen in
the log, DataFlash CMD); a file, a scenario TOML or a built-in scenario name as for ``apf-mav fly``
(:mod:`apf_mav.formats.resolve`; a scenario also brings its obstacles, gains and airframe). Without
``--mission``, the log's mission when it has one; with none, the state and the log's commands are
written without apf-mav's. ``--refly`` flies the mission again, closed loop (:func:`.cli.refly`).

Nothing heavy is imported at module import: pymavlink, matplotlib and tqdm only in functions.
"""

from __future__ import annotations

from ...errors import InputError
from ...formats.tlog import log_format
from .outputs import COLUMNS, ReplayRow, read_csv, write_outputs
from .setup import ReplayOptions, ReplayResult

__all__ = ["COLUMNS", "ReplayOptions", "ReplayResult", "ReplayRow", "read_csv", "replay", "write_outputs"]


def replay(opts: ReplayOptions) -> ReplayResult:
    """Replay a tlog, a DataFlash log or a PX4 ULog (told apart by their first bytes)."""
    if not (0.5 <= opts.rate_hz <= 200.0):
        raise InputError("--rate", f"must be within 0.5..200 Hz, got {opts.rate_hz!r}")
    fmt = log_format(opts.log)
    if fmt == "dataflash":
        from .dataflash import replay_dataflash

        return replay_dataflash(opts)
    if fmt == "ulog":
        from .ulog import replay_ulog

        return replay_ulog(opts)
    from .tlog import replay_tlog

    return replay_tlog(opts)
