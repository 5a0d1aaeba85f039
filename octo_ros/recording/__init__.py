"""Recording and replay of runs: rosbag2 bags with MCAP storage (``ros2 bag``, Foxglove, PlotJuggler).

- :mod:`.recorder`: :class:`Recorder` node (every topic of a run, raw CDR, flushed often, and the segment
  frames on ``/tf`` and ``/tf_static``, :class:`TfWriter`), :func:`add_recorder` (the launcher's
  ``--record DIR``), :func:`publish_run_info` (the run's settings, latched, so that a bag alone is enough to
  replay it).
- :mod:`.bag`: :func:`read_bag` / :func:`bag_info` on complete bags and on bags cut short (a killed
  recorder), :func:`recover_bag` (re-index a cut bag), :class:`BagWriter`.
- :mod:`.replay`: rebuild the run record, summary.json, the plots and the animation of
  ``scripts/simulate.py`` from a bag (:func:`replay_bag`), with the held and lost segments of its
  /diagnostics (:func:`segment_marks`).

Names are imported on first use, so that ``python -m octo_ros.recording.recorder`` runs cleanly and
reading a bag does not load matplotlib.
"""

import importlib

_WHERE = {
    "BagError": "bag",
    "BagInfo": "bag",
    "BagMessage": "bag",
    "BagWriter": "bag",
    "bag_info": "bag",
    "read_bag": "bag",
    "read_messages": "bag",
    "recover_bag": "bag",
    "Recorder": "recorder",
    "TfWriter": "recorder",
    "add_recorder": "recorder",
    "publish_run_info": "recorder",
    "run_info_dict": "recorder",
    "run_info_topic": "recorder",
    "ReplayError": "replay",
    "SegmentMarks": "replay",
    "segment_marks": "replay",
    "load_replay": "replay",
    "replay_bag": "replay",
}

__all__ = sorted(_WHERE)


def __getattr__(name):
    if name in _WHERE:
        return getattr(importlib.import_module(f".{_WHERE[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_WHERE))
