"""Connect to Ray (join a cluster or start a local one) and reserve CPUs for experiments."""

from __future__ import annotations

import logging
import os
import signal
import threading
from typing import Any

import ray
from ray.util.placement_group import placement_group, remove_placement_group
from ray.util.scheduling_strategies import (
    NodeAffinitySchedulingStrategy,
    PlacementGroupSchedulingStrategy,
)

from core import NUMERIC_PINS
from workers.versions import (
    ClusterRefusedError,
    VersionMismatchError,
    bit_deciding_versions,
    version_differences,
)

# What every actor's process must hold before it loads torch or NumPy, also on the nodes of a
# joined cluster, whose workers do not inherit this process's environment: OpenMP threads
# that sleep at barriers, and the numeric pins that give every AVX2 CPU the same bits (both
# in core/__init__.py).
ACTOR_RUNTIME_ENV = {
    "env_vars": {name: os.environ[name] for name in ("OMP_WAIT_POLICY", *NUMERIC_PINS)}
}
log = logging.getLogger(__name__)


def connect_ray(address: str | None = None, num_cpus: int | None = None) -> None:
    """Idempotent. Nodes of a joined cluster must have this package installed at the same
    versions (same image); a cluster with a node that differs is refused
    (VersionMismatchError), and left again."""
    if ray.is_initialized():
        return
    address = address or os.environ.get("RAY_ADDRESS") or None
    # A Ray driver replaces the SIGTERM handler with sys.exit; the caller's own handler
    # (the server's graceful shutdown) must survive it.
    main_thread = threading.current_thread() is threading.main_thread()
    sigterm = signal.getsignal(signal.SIGTERM) if main_thread else None
    if address:
        try:
            ray.init(address=address, log_to_driver=False)
        except ray.exceptions.AuthenticationError as error:
            raise ClusterRefusedError(
                f"the Ray cluster at {address} refused this pool ({str(error).split('.')[0]}). "
                "Give the pool the cluster's token in RAY_AUTH_TOKEN, with RAY_AUTH_MODE=token"
            ) from None
        try:
            check_node_versions()
        except VersionMismatchError:
            ray.shutdown()
            raise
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


@ray.remote(num_cpus=0)
def _node_versions() -> dict[str, str | None]:
    return bit_deciding_versions()


_checked_nodes: set[str] = set()


def check_node_versions(timeout: float = 120.0) -> None:
    """Raise VersionMismatchError if any alive node not yet checked runs other versions of
    Python or of the packages that decide the bits than this driver. (A task pinned to each
    node reports what that node's workers import.)"""
    ours = bit_deciding_versions()
    for node in ray.nodes():
        if not node["Alive"] or node["NodeID"] in _checked_nodes:
            continue
        pinned = NodeAffinitySchedulingStrategy(node["NodeID"], soft=False)
        theirs = ray.get(
            _node_versions.options(scheduling_strategy=pinned).remote(), timeout=timeout
        )
        differences = version_differences(ours, theirs)
        if differences:
            listed = "; ".join(f"{n} {t} there, {o} here" for n, (o, t) in differences.items())
            raise VersionMismatchError(
                f"node {node['NodeManagerAddress']} differs from this pool in the versions "
                f"that decide a run's bits: {listed}. Every node must run the same image "
                "(`metarl doctor` on each node compares it with requirements.lock)"
            )
        _checked_nodes.add(node["NodeID"])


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


def rollout_actor_count(asked: int | None) -> int:
    """Rollout actors for one experiment: as asked (default: every CPU), at most the CPUs.

    An actor holds one CPU; more actors than the cluster's CPUs would never be scheduled and
    their share of the epoch would wait forever.
    """
    cpus = cluster_cpus()
    if asked and asked > cpus:
        log.warning("%d rollout actors asked, the cluster has %d CPUs; using %d", asked, cpus, cpus)
    return min(asked or cpus, cpus)


class Reservation:
    """A share of one CPU per rollout actor of one experiment, held as a Ray placement group.

    A pool reserves before it claims, so an experiment is marked running only once its
    actors can start; what the cluster cannot place yet stays queued in the database, where
    any pool may take it. PACK keeps an experiment's actors on as few nodes as fit.
    With `experiments_per_cpu` above 1 each actor holds that fraction of a CPU: an
    experiment's actors sit idle while its learner updates, and another experiment's actors
    on the same CPUs sample meanwhile. Sharing changes no number (an episode group's draws
    depend only on its seed key; the learner's thread count is fixed).
    """

    def __init__(self, n_actors: int, experiments_per_cpu: int = 1) -> None:
        self.size = n_actors
        self.cpus_per_actor = 1 / experiments_per_cpu
        bundle = {"CPU": self.cpus_per_actor}
        self.group = placement_group([bundle] * n_actors, strategy="PACK")

    def wait(self, timeout: float) -> bool:
        """Placed within `timeout` seconds? (A pending group stays pending; ask again.)"""
        return bool(self.group.wait(timeout_seconds=timeout))

    def actor_options(self, index: int) -> dict[str, Any]:
        """Ray actor options that put rollout actor `index` on its reserved CPU."""
        strategy = PlacementGroupSchedulingStrategy(self.group, placement_group_bundle_index=index)
        return {"num_cpus": self.cpus_per_actor, "scheduling_strategy": strategy}

    def release(self) -> None:
        """Free the CPUs (the actors in them are killed by Ray if still alive)."""
        try:
            remove_placement_group(self.group)
        except Exception:  # the runtime is gone, and the group with it
            log.debug("could not remove placement group", exc_info=True)


class Cluster:
    """The worker pool's one door into Ray: join (or start) the runtime, check its nodes,
    tell whether it still answers, recover it, count its CPUs, reserve an experiment's."""

    def __init__(
        self,
        address: str | None,
        num_cpus: int | None,
        rollout_workers: int | None,
        experiments_per_cpu: int = 1,
    ) -> None:
        self.address = address
        self.num_cpus = num_cpus
        self.rollout_workers = rollout_workers
        self.experiments_per_cpu = experiments_per_cpu

    def connect(self) -> None:
        connect_ray(self.address, self.num_cpus)

    def alive(self) -> bool:
        return ray_alive()

    def recover(self) -> None:
        reconnect_ray(self.address, self.num_cpus)

    def experiments_that_fit(self) -> int:
        """How many experiments of the configured size the cluster's CPUs hold at once."""
        cpu_sets = max(1, cluster_cpus() // rollout_actor_count(self.rollout_workers))
        return cpu_sets * self.experiments_per_cpu

    def reserve(self) -> Reservation:
        """One experiment's rollout CPUs, after checking any node that joined since."""
        check_node_versions()
        return Reservation(rollout_actor_count(self.rollout_workers), self.experiments_per_cpu)
