"""The machine's numeric platform: what, besides the code and the packages, decides the bits.

torch picks its vectorised kernels by the CPU's instruction set (DEFAULT, AVX2, AVX512), MKL
its matrix products by the instruction set and the vendor, NumPy its float64 transcendental
functions by the instruction set; the same spec and seed, with the same packages, give other
last digits on another platform. An AMD EPYC with AVX2 runs the golden run with other returns
than the machines that recorded it first (7th digit, epoch 0), and with
`ATEN_CPU_CAPABILITY=default` or `MKL_CBWR=AVX2` with others again.

`core/__init__.py` pins all three to AVX2 on every CPU that has it (NUMERIC_PINS); the
platform of a pinned process is named `<vendor> AVX2 pinned`. One whose pins did not take
(a variable set otherwise by the caller, NumPy imported before `core`) is named by the
kernels it really runs, as before the pins: `AuthenticAMD AVX512`.
"""

from __future__ import annotations

import os

import numpy as np
import torch

from core import NUMERIC_PINS, cpuinfo_field


def cpu_vendor() -> str:
    """`GenuineIntel`, `AuthenticAMD`, ...; `unknown` where the kernel does not say."""
    return cpuinfo_field("vendor_id") or "unknown"


def pinned() -> bool:
    """Whether this process runs the pinned kernels: torch's AVX2, MKL's AVX2 branch and no
    AVX-512 in NumPy."""
    numpy_features: dict[str, bool] = np._core._multiarray_umath.__cpu_features__  # type: ignore[attr-defined]
    return (
        bool(NUMERIC_PINS)
        and torch.backends.cpu.get_cpu_capability() == "AVX2"
        and os.environ.get("MKL_CBWR") == NUMERIC_PINS["MKL_CBWR"]
        and not numpy_features.get("X86_V4", False)
    )


def numeric_platform() -> str:
    """`AuthenticAMD AVX2 pinned`: the CPU's vendor, the kernels torch dispatches to on it and
    whether the numeric pins hold (`AuthenticAMD AVX2` where they do not)."""
    capability = torch.backends.cpu.get_cpu_capability()
    return f"{cpu_vendor()} {capability}{' pinned' if pinned() else ''}"
