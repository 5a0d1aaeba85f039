"""RViz markers of the arm (visualization_msgs/MarkerArray): built as messages, and encoded fast as CDR.

:func:`arm_markers` builds the message: the N+1 plates (cylinders), the 6N legs (one line list) and the tip
(a sphere). :class:`MarkerEncoder` gives the same message as serialized CDR in a few tens of microseconds
instead of milliseconds: for an arm of N segments the message's layout is fixed (N+3 markers, 12N points,
fixed strings), so it is serialized once with a distinct marker value in every field that changes, the
offset of each is found, and every state writes its numbers into a copy of those bytes. Where a layout
cannot be mapped (an unusual serializer), the encoder says so and :meth:`MarkerEncoder.encode` serializes
:func:`arm_markers` itself.
"""
from __future__ import annotations

import struct

import numpy as np
from geometry_msgs.msg import Point, Pose, Quaternion
from rclpy.serialization import serialize_message
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from octo_ros.kinematics.quaternion import rotation_to_quaternion
from octo_ros.ros.conversions import ns_to_time
from octo_ros.ros.names import WORLD_FRAME
from octo_ros.sim import plate_radii

__all__ = ["arm_markers", "MarkerEncoder"]


def _color(r, g, b, a=1.0):
    return ColorRGBA(r=float(r), g=float(g), b=float(b), a=float(a))


def _world_points(arm, G_T, local_T):
    """(12N, 3) the legs' end points in the frame of G_T: a_1 b_1 a_2 b_2 ... (a line list), m."""
    a, b = arm.joint_points(local_T)                                   # (N, 6, 3) in F_{i-1} / F_i
    wa = np.einsum("nij,nkj->nki", G_T[:-1, :3, :3], a) + G_T[:-1, None, :3, 3]
    wb = np.einsum("nij,nkj->nki", G_T[1:, :3, :3], b) + G_T[1:, None, :3, 3]
    return np.stack([wa, wb], axis=2).reshape(-1, 3)


def arm_markers(arm, G_T, local_T, stamp_ns, frame=WORLD_FRAME):
    """RViz markers of the arm: the N+1 plates (cylinders), the 6N legs (one line list) and the tip (sphere).

    :param arm: :class:`~octo_ros.kinematics.ArmModel`.
    :param G_T: (N+1, 4, 4) global poses of the base and every end plate.
    :param local_T: (N, 4, 4) local poses (for the radii and the joint points).
    :param stamp_ns: stamp, ns.  :param frame: frame of G_T.
    :return: visualization_msgs/MarkerArray.
    """
    stamp = ns_to_time(stamp_ns)
    radii = plate_radii(arm, local_T)
    markers = []
    # every plate's pose in one batched quaternion call (a Pose per plate through matrix_to_pose costs ~50 us each)
    q = rotation_to_quaternion(G_T[:, :3, :3]).tolist()
    p = G_T[:, :3, 3].tolist()
    poses = [Pose(position=Point(x=pi[0], y=pi[1], z=pi[2]), orientation=Quaternion(x=qi[0], y=qi[1], z=qi[2], w=qi[3]))
             for pi, qi in zip(p, q)]
    for i in range(arm.N + 1):
        m = Marker(ns="plates", id=i, type=Marker.CYLINDER, action=Marker.ADD, pose=poses[i],
                   color=_color(0.85, 0.45, 0.2, 0.8))
        m.header.stamp, m.header.frame_id = stamp, frame
        m.scale.x = m.scale.y = float(2.0 * radii[i])
        m.scale.z = 0.005
        markers.append(m)
    pts = _world_points(arm, G_T, local_T)
    legs = Marker(ns="legs", id=0, type=Marker.LINE_LIST, action=Marker.ADD, color=_color(0.2, 0.5, 0.9))
    legs.header.stamp, legs.header.frame_id = stamp, frame
    legs.pose.orientation.w = 1.0
    legs.scale.x = 0.006
    legs.points = [Point(x=x, y=y, z=z) for x, y, z in pts.tolist()]
    markers.append(legs)
    tip = Marker(ns="tip", id=0, type=Marker.SPHERE, action=Marker.ADD, pose=poses[-1],
                 color=_color(0.1, 0.8, 0.2))
    tip.header.stamp, tip.header.frame_id = stamp, frame
    tip.scale.x = tip.scale.y = tip.scale.z = 0.05
    markers.append(tip)
    return MarkerArray(markers=markers)


class _Marks:
    """Distinct marker values for the fields of a prototype message, and where they land in its bytes."""

    DOUBLE0 = 0x7FE1_2345_0000_0000     # bits of a large finite double no real field holds (exponent 0x7fe)

    def __init__(self):
        self.doubles, self.ints = [], []

    def double(self):
        value = struct.unpack("<d", struct.pack("<Q", self.DOUBLE0 + len(self.doubles)))[0]
        self.doubles.append(value)
        return value

    def int(self, base):
        value = base + len(self.ints)
        self.ints.append(value)
        return value

    @staticmethod
    def where(words: np.ndarray, values) -> np.ndarray:
        """Index of each of ``values`` in ``words`` (each must occur exactly once), in one pass."""
        values = np.asarray(values, dtype=words.dtype)
        hit = np.flatnonzero(np.isin(words, values))
        found = words[hit]
        order = np.argsort(found, kind="stable")
        if len(hit) != len(values) or np.any(found[order] != np.sort(values)):
            raise ValueError("a marked field is not found exactly once at a plain-CDR aligned offset")
        return hit[order][np.argsort(np.argsort(values))]


class MarkerEncoder:
    """:func:`arm_markers` of an arm as serialized CDR, for a given arm and frame (see the module docstring).

    :param arm: :class:`~octo_ros.kinematics.ArmModel`.  :param frame: frame of the poses given to encode.
    """

    def __init__(self, arm, frame=WORLD_FRAME):
        self.arm, self.frame = arm, frame
        self.fast = False
        try:
            self._map()
            self.fast = True
        except (ValueError, AssertionError):      # pragma: no cover - a serializer with another layout
            self.fast = False

    def _map(self):
        arm = self.arm
        N = arm.N
        proto = arm_markers(arm, arm.chain(arm.home_local_T()), arm.home_local_T(), 0, self.frame)
        marks = _Marks()
        plates, legs, tip = proto.markers[:N + 1], proto.markers[N + 1], proto.markers[N + 2]
        tip.pose = Pose()                 # arm_markers shares the last plate's Pose object with the tip
        poses = plates + [tip]
        for m in poses:
            for f in (m.pose.position, m.pose.orientation):
                for k in ("x", "y", "z") + (("w",) if f is m.pose.orientation else ()):
                    setattr(f, k, marks.double())
        for m in plates:
            m.scale.x, m.scale.y = marks.double(), marks.double()
        for pt in legs.points:
            pt.x, pt.y, pt.z = marks.double(), marks.double(), marks.double()
        n_d = len(marks.doubles)
        for m in proto.markers:
            m.header.stamp = type(m.header.stamp)()    # arm_markers shares one Time object too
            m.header.stamp.sec = marks.int(0x5A5A_0000)
        for m in proto.markers:
            m.header.stamp.nanosec = marks.int(0x2B5A_0000)
        data = serialize_message(proto)
        # doubles sit at offsets 4 + 8 j (CDR aligns to 8 after the 4-byte encapsulation), integers at 4 j
        u64 = np.frombuffer(data, dtype="<u8", count=(len(data) - 4) // 8, offset=4)
        u32 = np.frombuffer(data, dtype="<u4", count=len(data) // 4)
        d_idx = _Marks.where(u64, [_Marks.DOUBLE0 + k for k in range(len(marks.doubles))])
        i_idx = _Marks.where(u32, marks.ints)
        self._template = bytearray(data)
        n_pose = 7 * (N + 2)
        self._pose_idx = d_idx[:n_pose].reshape(N + 2, 7)               # plates 0..N, then the tip
        self._scale_idx = d_idx[n_pose:n_pose + 2 * (N + 1)].reshape(N + 1, 2)
        self._point_idx = d_idx[n_pose + 2 * (N + 1):n_d].reshape(12 * N, 3)
        self._sec_idx = i_idx[:N + 3]
        self._nsec_idx = i_idx[N + 3:]

    def encode(self, G_T, local_T, stamp_ns: int) -> bytes:
        """Serialized visualization_msgs/MarkerArray equal to ``arm_markers(arm, G_T, local_T, stamp_ns, frame)``.

        :param G_T: (N+1, 4, 4) global poses (in ``frame``).  :param local_T: (N, 4, 4) local poses.
        :param stamp_ns: stamp, ns.
        """
        if not self.fast:                         # pragma: no cover - see the module docstring
            return serialize_message(arm_markers(self.arm, G_T, local_T, stamp_ns, self.frame))
        buf = bytearray(self._template)
        f64 = np.frombuffer(buf, dtype="<f8", count=(len(buf) - 4) // 8, offset=4)
        u32 = np.frombuffer(buf, dtype="<u4", count=len(buf) // 4)
        pq = np.concatenate([G_T[:, :3, 3], rotation_to_quaternion(G_T[:, :3, :3])], axis=1)   # (N+1, 7)
        f64[self._pose_idx[:-1]] = pq
        f64[self._pose_idx[-1]] = pq[-1]
        f64[self._scale_idx] = 2.0 * plate_radii(self.arm, local_T)[:, None]
        f64[self._point_idx] = _world_points(self.arm, G_T, local_T)
        sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
        u32[self._sec_idx] = sec & 0xFFFFFFFF      # int32 sec, two's complement for a negative stamp
        u32[self._nsec_idx] = nsec
        return bytes(buf)
