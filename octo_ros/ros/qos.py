"""QoS profiles of the node graph's streams."""
from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

__all__ = ["state_qos", "record_qos", "latched_qos"]


def state_qos(depth: int = 100):
    """QoS of every stream of the graph: reliable, volatile, keep-last ``depth``.

    In lock-step at most one message per topic is in flight per cycle (plus the start-up resends), so any
    depth >= 2 never drops; the default leaves room for observers that lag (the recorder).
    """
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=int(depth), reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def record_qos(depth: int = 100):
    """QoS of the streams the run record is made of (``simulator/tip_pose``, ``segment_NN/chain``,
    ``controller/target``, ``/diagnostics``): as :func:`state_qos` but transient-local.

    Their writers keep the last ``depth`` messages for readers that match late, and the launcher's
    collector reads them transient-local: across processes a reader can count a writer as matched before
    the writer has matched it, and a reliable volatile writer never delivers what it published before
    that, which lost the first chain of a ``--processes`` run in 4 of about 20 starts and stalled the lock-step
    record for ever. Every other reader keeps volatile durability (compatible with these writers), so a
    node that joins or restarts late does not replay old states.
    """
    qos = state_qos(depth)
    qos.durability = DurabilityPolicy.TRANSIENT_LOCAL
    return qos


def latched_qos():
    """QoS of the reference path: reliable, transient-local, depth 1 (late subscribers get the last one)."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


