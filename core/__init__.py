"""The paper's methods in rooms by concern, floors from the ground up: this module and
numbers, streams, machine (the ground: numeric pins, JSON numbers, random streams); envs;
algo; weighting; specs; analysis; run. A room imports its own floor and those below.

This module sets the numeric pins before torch or NumPy loads.
"""

import os
from pathlib import Path

# Before torch loads OpenMP: threads that wait at a barrier sleep instead of spinning. On a
# busy machine (rollout actors, the API and the learner sharing the cores) a spinning
# thread steals the core its partner needs, and a meta-update took 6-20x longer
# (benchmarks/learner_load.py). Scheduling only: the work split, hence every bit, is the same.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")


def cpuinfo_field(name: str, cpuinfo: Path = Path("/proc/cpuinfo")) -> str | None:
    """The value of the first `name : value` line of /proc/cpuinfo (`vendor_id`, `flags`);
    None where the kernel does not say. Here, not in core/machine.py: the pins below need it
    before torch loads."""
    try:
        text = cpuinfo.read_text()
    except OSError:
        return None
    for line in text.splitlines():
        key, _, value = line.partition(":")
        if key.strip() == name:
            return value.strip()
    return None


def _has_avx2() -> bool:
    flags = (cpuinfo_field("flags") or "").split()
    return "avx2" in flags and "fma" in flags


# The numeric pins: every x86-64 CPU with AVX2 and FMA runs the same kernels, so that the same
# spec, seed and packages give the same bits on an AVX2 host and an AVX-512 one. Each library
# otherwise picks its kernels by the CPU: torch's vectorised ops (AVX2 or AVX512), MKL's
# matrix products (by instruction set and vendor) and NumPy's float64 exp, log and friends
# (X86_V4, AVX-512 only). A run of the direct weightings departed in the 16th digit from
# epoch 1 on an AVX-512 host without them. Each is read by its library lazily or at import,
# so they are set here, before torch or NumPy is loaded by anything of ours; a variable the
# caller set is kept (core/machine.py names the platform that results either way).
NUMERIC_PINS = (
    {
        "ATEN_CPU_CAPABILITY": "avx2",
        "MKL_CBWR": "AVX2",
        "NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR",
    }
    if _has_avx2()
    else {}
)
for _name, _value in NUMERIC_PINS.items():
    os.environ.setdefault(_name, _value)
