"""Row-wise arithmetic over K envs that Meta-World leaves to NumPy and SciPy: the norm of
each row, and the quaternion of each rotation matrix."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np


def norm(v: np.ndarray) -> np.ndarray:
    """Euclidean norm over the last axis (np.linalg.norm of each row)."""
    squares = v * v
    total: np.ndarray = squares[..., 0]
    for i in range(1, v.shape[-1]):
        total = total + squares[..., i]
    root: np.ndarray = np.sqrt(total)
    return root


def _quaternion_cases(m: np.ndarray, trace: np.ndarray) -> tuple[Callable[[], np.ndarray], ...]:
    """SciPy's four candidates (x, y, z, w) from a (K, 9) row-major matrix, each as SciPy
    writes it: one for each diagonal entry, and one for the trace."""
    m00, m01, m02, m10, m11, m12, m20, m21, m22 = m.T
    return (
        lambda: np.stack((1 - trace + 2 * m00, m10 + m01, m20 + m02, m21 - m12), axis=1),
        lambda: np.stack((m10 + m01, 1 - trace + 2 * m11, m21 + m12, m02 - m20), axis=1),
        lambda: np.stack((m20 + m02, m21 + m12, 1 - trace + 2 * m22, m10 - m01), axis=1),
        lambda: np.stack((m21 - m12, m02 - m20, m10 - m01, 1 + trace), axis=1),
    )


def scipy_quaternion(matrix: np.ndarray) -> np.ndarray:
    """(x, y, z, w) of (K, 9) rotation matrices by SciPy's `from_matrix` algorithm (Markley's:
    the candidate of the largest of the diagonal and the trace), which Meta-World calls."""
    m = matrix.reshape(-1, 9)
    trace = m[:, 0] + m[:, 4] + m[:, 8]
    choice = np.argmax(np.stack((m[:, 0], m[:, 4], m[:, 8], trace), axis=1), axis=1)
    cases = _quaternion_cases(m, trace)
    first = int(choice[0])
    if (choice == first).all():  # the usual case: one rotation's K copies, near each other
        quat = cases[first]()
    else:
        quat = np.stack([case() for case in cases])[choice, np.arange(len(m))]
    normalised: np.ndarray = quat / norm(quat)[:, None]
    return normalised
