"""The machine's numeric platform: what, besides the code and the packages, decides the bits.

torch picks its vectorised kernels by the CPU's instruction set (DEFAULT, AVX2, AVX512), and
MKL its matrix products by the instruction set and the vendor; the same spec and seed, with
the same packages, give other last digits on another platform. An AMD EPYC with AVX2 runs the
golden run with other returns than the machines that recorded it first (7th digit, epoch 0),
and with `ATEN_CPU_CAPABILITY=default` with others again.
"""

from __future__ import annotations

from pathlib import Path

import torch


def cpu_vendor(cpuinfo: Path = Path("/proc/cpuinfo")) -> str:
    """`GenuineIntel`, `AuthenticAMD`, ...; `unknown` where the kernel does not say."""
    try:
        text = cpuinfo.read_text()
    except OSError:
        return "unknown"
    for line in text.splitlines():
        key, _, value = line.partition(":")
        if key.strip() == "vendor_id":
            return value.strip()
    return "unknown"


def numeric_platform() -> str:
    """`AuthenticAMD AVX2`: the CPU's vendor and the kernels torch dispatches to on it."""
    return f"{cpu_vendor()} {torch.backends.cpu.get_cpu_capability()}"
