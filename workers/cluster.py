"""Connect to Ray: join a cluster (`RAY_ADDRESS` / an address) or start a local one."""

from __future__ import annotations

import os
import signal
import threading

import ray


def connect_ray(address: str | None = None, num_cpus: int | None = None) -> None:
    """Idempotent. Nodes of a joined cluster must have this package installed (same image)."""
    if ray.is_initialized():
        return
    address = address or os.environ.get("RAY_ADDRESS") or None
    # A Ray driver replaces the SIGTERM handler with sys.exit; the caller's own handler
    # (the server's graceful shutdown) must survive it.
    main_thread = threading.current_thread() is threading.main_thread()
    sigterm = signal.getsignal(signal.SIGTERM) if main_thread else None
    if address:
        ray.init(address=address, log_to_driver=False)
    else:
        # Ray starts its workers at nice 15, which starves rollouts on a machine that also
        # runs the API and the driver; experiments are this machine's main work.
        os.environ.setdefault("RAY_worker_niceness", "0")
        # "local": always a new instance, never a `ray start` cluster found on this machine.
        ray.init(address="local", num_cpus=num_cpus, include_dashboard=False, log_to_driver=False)
    if sigterm is not None:
        signal.signal(signal.SIGTERM, sigterm)


@ray.remote(num_cpus=0)
def _ping() -> bool:
    return True


def ray_alive(timeout: float = 30.0) -> bool:
    """Can this driver still schedule work? (A task round trip through raylet and worker.)"""
    if not ray.is_initialized():
        return False
    try:
        return bool(ray.get(_ping.remote(), timeout=timeout))
    except Exception:  # any failure of the runtime itself means: not usable
        return False


def reconnect_ray(address: str | None = None, num_cpus: int | None = None) -> None:
    """Drop the broken runtime (or connection) and start (or join) a new one."""
    ray.shutdown()
    connect_ray(address, num_cpus)


def cluster_cpus() -> int:
    return int(ray.cluster_resources().get("CPU", 1))
