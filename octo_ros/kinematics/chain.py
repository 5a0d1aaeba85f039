"""Global poses of the segments: the chain of Eq. 8 and the tip-to-base back-propagation of Eq. 15."""
import numpy as np

from octo_ros.kinematics.se3 import inv_T, prefix_products


def chain(local_T, G_T_0=None):
    """Eq. 8: G_T_i = G_T_{i-1} i-1_T_i for every segment.

    :param local_T: (N, 4, 4) local poses i-1_T_i.
    :param G_T_0: (4, 4) pose of the robot base in the world (default identity).
    :return: (N+1, 4, 4) G_T_0 (base) .. G_T_N (tip).
    """
    local_T = np.asarray(local_T, dtype=float)
    G_T_0 = np.eye(4) if G_T_0 is None else np.asarray(G_T_0, dtype=float)
    out = np.empty((len(local_T) + 1, 4, 4))
    out[0] = G_T_0
    out[1:] = G_T_0 @ prefix_products(local_T)
    return out


def back_propagate(G_T_tip, local_T):
    """Eq. 15 from the tip down: G_T_{i-1} = G_T_i (i-1_T_i)^-1, for i = N .. 1.

    With an exact tip pose this reproduces :func:`chain` (G_T_0 = base) to round-off; with a measured
    one, G_T_0 differs from the true base by the measurement error.

    :param G_T_tip: (4, 4) measured tip pose G_T_N.
    :param local_T: (N, 4, 4) local poses i-1_T_i as reported by the segments.
    :return: (N+1, 4, 4) G_T_0 .. G_T_N.
    """
    local_T = np.asarray(local_T, dtype=float)
    n = len(local_T)
    out = np.empty((n + 1, 4, 4))
    out[n] = G_T_tip
    # Q_j = (N-1_T_N)^-1 ... (N-j_T_{N-j+1})^-1, so G_T_{N-j} = G_T_N Q_j
    out[:n] = (np.asarray(G_T_tip, dtype=float) @ prefix_products(inv_T(local_T[::-1])))[::-1]
    return out


def recover_local(G_T_tip, local_T, i, G_T_0=None):
    """Eq. 15 for one unknown segment: its local pose from the tip pose and the other N-1 local poses.

    i-1_T_i = (G_T_{i-1})^-1 G_T_N (i_T_N)^-1, with G_T_{i-1} = G_T_0 0_T_1 ... i-2_T_{i-1} from the base side
    (Eq. 8) and i_T_N = i_T_{i+1} ... N-1_T_N from the tip side.

    :param G_T_tip: (4, 4) measured tip pose G_T_N.
    :param local_T: (N, 4, 4) local poses; row ``i`` (the unknown one) is ignored.
    :param i: 0-based index of the unknown segment (segment i+1).
    :param G_T_0: (4, 4) base pose (default identity).
    :return: (4, 4) the recovered local pose of segment i+1.
    """
    local_T = np.asarray(local_T, dtype=float)
    G_T_0 = np.eye(4) if G_T_0 is None else np.asarray(G_T_0, dtype=float)
    G_T_before = G_T_0 @ prefix_products(local_T[:i])[-1] if i > 0 else G_T_0
    i_T_N = prefix_products(local_T[i + 1:])[-1] if i + 1 < len(local_T) else np.eye(4)
    return inv_T(G_T_before) @ np.asarray(G_T_tip, dtype=float) @ inv_T(i_T_N)
