"""The isovolumetric rule (Eqs. 6-7) and the fold it creates.

A segment is a frustum of height h = ||p|| with base radius r_a and end radius alpha r_a. Its volume
s = (pi/3) h r_a^2 (1 + alpha + alpha^2) (Eq. 6) is held constant by setting r_a from h (Eq. 7), so
r_a^2 = c / h with c = 3 s / (pi (1 + alpha + alpha^2)).

The fold (DESIGN.md section 2): for a straight segment every leg has length l^2 = h^2 + rho^2, where
rho^2 = r_a^2 (1 - alpha + alpha^2) is the squared horizontal offset of its two joints (they are 60 deg
apart in the octahedral layout). With rho^2 proportional to 1/h, dl/dh = 0 at h*^3 = c (1 - alpha +
alpha^2) / 2: below h* the segment is squat (longer legs make it shorter), at h* its inverse Jacobian is
singular and legs shorter than l(h*) are unreachable.
"""
import numpy as np


def volume_constant(volumes, alpha):
    """c = r_a^2 h of Eq. 7 for given volumes.

    :param volumes: (N,) segment volumes s_i, m^3.
    :param alpha: ratio r_b / r_a (Eq. 5).
    :return: (N,) c_i, m^3.
    """
    return 3.0 * np.asarray(volumes, dtype=float) / (np.pi * (1.0 + alpha + alpha * alpha))


def base_radius(height, c):
    """Eq. 7: base radius that keeps the volume for a segment height.

    :param height: (N,) segment heights ||p_i||, m (> 0).
    :param c: (N,) volume constants from :func:`volume_constant`, m^3.
    :return: (N,) base radii r_a,i, m.
    """
    return np.sqrt(c / height)


def frustum_volume(height, r_a, r_b):
    """Eq. 6 written for measured radii: (pi/3) h (r_a^2 + r_a r_b + r_b^2).

    :param height: (N,) heights, m.  :param r_a: (N,) base radii, m.  :param r_b: (N,) end radii, m.
    :return: (N,) volumes, m^3.
    """
    return np.pi / 3.0 * height * (r_a * r_a + r_a * r_b + r_b * r_b)


def fold_height(c, alpha):
    """Height h* of the fold of a straight segment, where dl/dh = 0.

    :param c: (N,) volume constants, m^3.
    :param alpha: ratio r_b / r_a.
    :return: (N,) h*_i, m. Segments with ||p_i|| < h*_i are on the squat branch.
    """
    return np.cbrt(np.asarray(c, dtype=float) * (1.0 - alpha + alpha * alpha) / 2.0)
