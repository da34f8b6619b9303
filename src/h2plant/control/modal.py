"""Modal coordinates of the four corners: heave, pitch, roll and warp (``modal_transform``)."""

from __future__ import annotations

import numpy as np

CORNERS = ("fl", "fr", "rl", "rr")
MODAL_NAMES = ("heave", "pitch_m", "roll_m", "warp")


def modal_transform():
    """Corner -> modal matrix ``M`` (4x4), its inverse and the names.

    ``q_modal = M q_corner`` with ``q_corner = (fl, fr, rl, rr)`` and ``heave = (fl + fr + rl +
    rr)/4``, ``pitch_m = (fl + fr - rl - rr)/4`` (front minus rear), ``roll_m = (fl - fr + rl -
    rr)/4`` (left minus right), ``warp = (fl - fr - rl + rr)/4``. Rows are orthogonal, ``M M^T
    = I/4``, so ``M^-1 = 4 M^T``. Returns ``(M, M_inv, modal_names, corner_names)``.
    """
    H = np.array([[1, 1, 1, 1], [1, 1, -1, -1], [1, -1, 1, -1], [1, -1, -1, 1]], float)
    return H / 4.0, H.T.copy(), list(MODAL_NAMES), list(CORNERS)


def _modal_rows(out_names, prefix):
    idx = []
    for c in CORNERS:
        n = f"{prefix}_{c}"
        if n not in out_names:
            raise ValueError(f"modal = {prefix!r}: no output {n!r}; expected a prefix with four "
                             f"corner outputs such as 'stroke' or 'F_susp'")
        idx.append(out_names.index(n))
    names = list(MODAL_NAMES) if prefix == "stroke" else [f"{prefix}_{m}" for m in MODAL_NAMES]
    return idx, names
