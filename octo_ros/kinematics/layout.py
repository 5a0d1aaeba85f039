"""Joint layouts of one Gough-Stewart segment (Eq. 4), as unit-radius points.

The paper prints Eq. 4 with columns 1-2, 3-4 and 5-6 of A equal, and the same for B: legs 2k-1 and
2k then join the same two points, so the segment has only three distinct legs and its 6x6 Jacobian
has rank 3 (DESIGN.md E1). The package keeps A as printed and shifts the platform points by one
column, which gives the octahedral 3-3 layout: base point 150 deg feeds platform points 90 and 210 deg,
and so on, so odd legs lean one way and even legs the other ("alternate legs +/-d = twist").
"""
import numpy as np


def circle_points(angles_deg):
    """Points on the unit circle in the z = 0 plane.

    :param angles_deg: (6,) angles, degrees.
    :return: (6, 3) points.
    """
    a = np.deg2rad(np.asarray(angles_deg, dtype=float))
    return np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], axis=-1)


#: Base points of Eq. 4 (columns of A / r_a): 150, 150, 270, 270, 30, 30 degrees.
A_HAT = circle_points([150, 150, 270, 270, 30, 30])
#: Platform points of Eq. 4 as printed (columns of B / r_b): 90, 90, 210, 210, 330, 330 degrees.
B_HAT_EQ4 = circle_points([90, 90, 210, 210, 330, 330])
#: Platform points of the octahedral 3-3 layout: B shifted by one column, 90, 210, 210, 330, 330, 90.
B_HAT_OCTAHEDRAL = circle_points([90, 210, 210, 330, 330, 90])

LAYOUTS = {
    "octahedral": (A_HAT, B_HAT_OCTAHEDRAL),
    "paper_eq4": (A_HAT, B_HAT_EQ4),
}


def get_layout(name):
    """Unit-radius base and platform points of a named layout.

    :param name: "octahedral" (default of the package) or "paper_eq4" (Eq. 4 as printed, rank 3).
    :return: (A_hat (6, 3), B_hat (6, 3)).
    """
    try:
        return LAYOUTS[name]
    except KeyError:
        raise ValueError(f"unknown joint layout {name!r}; valid: {', '.join(LAYOUTS)}") from None
