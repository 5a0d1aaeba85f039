"""The tip Jacobian of the whole arm, exact (replaces Eqs. 12-13, DESIGN.md E4).

Eq. 13 with Eq. 12's adjoint gives, in its upper half, the velocity of the point at the global origin,
not of the tip. Here the columns of segment i map its local twist xi_i = (v, w) (in F_{i-1}, see
:mod:`octo_ros.kinematics.legs`) to the tip velocity through the lever arm from F_i's origin to the tip:

    d p_tip = G_R_{i-1} v - [G_p_tip - G_p_i]x G_R_{i-1} w,

and the leg rates through the segment inverse Jacobian M_i (dL_i = M_i xi_i), so J_v block i =
Lambda_i M_i^-1.
"""
import numpy as np

from octo_ros.kinematics.so3 import skew


def lever_arms(G_T):
    """Lever-arm matrix Lambda (3, 6N): tip velocity from the stacked local segment twists.

    :param G_T: (N+1, 4, 4) global poses G_T_0 .. G_T_N.
    :return: (N, 3, 6) blocks Lambda_i; ``blocks.transpose(1, 0, 2).reshape(3, 6N)`` is Lambda.
    """
    G_T = np.asarray(G_T, dtype=float)
    G_R_prev = G_T[:-1, :3, :3]
    r = G_T[-1, :3, 3][None, :] - G_T[1:, :3, 3]
    blocks = np.empty((len(G_R_prev), 3, 6))
    blocks[:, :, :3] = G_R_prev
    blocks[:, :, 3:] = -skew(r) @ G_R_prev
    return blocks


def angular_blocks(G_T):
    """Angular rows of the tip twist: tip angular velocity from each local twist, (N, 3, 6) = [0, G_R_{i-1}]."""
    G_T = np.asarray(G_T, dtype=float)
    blocks = np.zeros((len(G_T) - 1, 3, 6))
    blocks[:, :, 3:] = G_T[:-1, :3, :3]
    return blocks


def stack_blocks(blocks):
    """(N, r, 6) per-segment blocks to the (r, 6N) matrix in the joint order of Eq. 9."""
    n, r, _ = blocks.shape
    return blocks.transpose(1, 0, 2).reshape(r, 6 * n)


def leg_space_blocks(blocks, M):
    """Blocks Lambda_i M_i^-1: from local-twist columns to leg-rate columns.

    :param blocks: (N, r, 6) twist blocks.  :param M: (N, 6, 6) segment inverse Jacobians.
    :return: (N, r, 6).
    """
    return np.swapaxes(np.linalg.solve(np.swapaxes(M, 1, 2), np.swapaxes(blocks, 1, 2)), 1, 2)
