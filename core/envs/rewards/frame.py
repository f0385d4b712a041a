"""One step's positions and rotations over K envs, by name: what a covered class's reward
and observation read from MuJoCo."""

from __future__ import annotations

import numpy as np

from core.envs.rewards.vectors import scipy_quaternion


class Frame:
    """The positions and rotations of one step, over K envs, by name: `body("obj")` is (K, 3)."""

    def __init__(
        self, bodies: tuple[str, ...], sites: tuple[str, ...], geoms: tuple[str, ...], k: int
    ) -> None:
        self._body = {name: i for i, name in enumerate(bodies)}
        self._site = {name: i for i, name in enumerate(sites)}
        self._geom = {name: i for i, name in enumerate(geoms)}
        self.body_pos = np.empty((k, len(bodies), 3))
        self.body_quat = np.empty((k, len(bodies), 4))
        self.site_pos = np.empty((k, len(sites), 3))
        self.site_mat = np.empty((k, len(sites), 9))
        self.geom_pos = np.empty((k, len(geoms), 3))
        self.geom_mat = np.empty((k, len(geoms), 9))
        self.qpos: np.ndarray = np.empty((k, 0))
        self.joint_address: dict[str, int] = {}
        self.tcp_center: np.ndarray = np.empty((k, 3))
        self.pads_y: np.ndarray = np.empty((k, 2))

    def body(self, name: str) -> np.ndarray:
        return self.body_pos[:, self._body[name]]

    def body_quaternion(self, name: str) -> np.ndarray:
        return self.body_quat[:, self._body[name]]

    def site(self, name: str) -> np.ndarray:
        return self.site_pos[:, self._site[name]]

    def site_matrix(self, name: str) -> np.ndarray:
        return self.site_mat[:, self._site[name]]

    def joint(self, name: str) -> np.ndarray:
        """A one-number joint's position, (K,)."""
        return self.qpos[:, self.joint_address[name]]

    def geom(self, name: str) -> np.ndarray:
        return self.geom_pos[:, self._geom[name]]

    def geom_matrix(self, name: str) -> np.ndarray:
        return self.geom_mat[:, self._geom[name]]

    def geom_quaternion(self, name: str) -> np.ndarray:
        """(x, y, z, w) of a geom's rotation, as Meta-World's SciPy `Rotation` gives it."""
        return scipy_quaternion(self.geom_matrix(name))

    def site_quaternion(self, name: str) -> np.ndarray:
        return scipy_quaternion(self.site_matrix(name))

    def gathered(self) -> None:
        """After the positions are in: what every reward reads, computed once a step."""
        # The point between the two fingers (Meta-World's `tcp_center`).
        self.tcp_center = (self.site("rightEndEffector") + self.site("leftEndEffector")) / 2.0
        # The y of the left and the right pad, (K, 2), as the caging rewards pair them.
        self.pads_y = self.body_pos[:, [self._body["leftpad"], self._body["rightpad"]], 1]
