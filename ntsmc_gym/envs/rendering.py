"""Rendering of ``ArmTracking-v0``: the camera, the frame size and the reference marker.

Rendering only *looks* at the simulation. The camera matrices are computed once; the marker
(the desired tool position, the forward kinematics of the reference ``q_ref`` at the current
step) is a PyBullet body with a visual shape only, no collision shape and no mass, created in
the env's own world after the arm and moved with ``resetBasePositionAndOrientation``. The
arm's trajectory is therefore the same bit for bit with rendering on or off
(``tests/test_gym_conformity.py`` checks it).

>>> Camera(yaw=90.0).distance, Camera.from_value({"pitch": -30}).pitch
(1.5, -30.0)
"""

from __future__ import annotations

import dataclasses
import os
import sys
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from ntsmc_gym.envs._pybullet import pb
from ntsmc_gym.envs.knobs import check_fields, documented, knob, number, vector
from ntsmc_gym.robots import RobotSpec

__all__ = ["MAX_RENDER_SIZE", "Camera", "SceneRenderer", "check_render_size",
           "display_available"]

#: Largest frame side, pixels.
MAX_RENDER_SIZE = 4096
#: Radius of the reference marker, m.
MARKER_RADIUS = 0.025
#: Its colour (RGBA): green, slightly transparent.
MARKER_RGBA = (0.1, 0.8, 0.2, 0.8)


def display_available() -> bool:
    """Whether PyBullet's GUI (``render_mode="human"``) can open a window here: always on
    Windows and macOS, on Linux and other X11 systems only with ``DISPLAY`` set."""
    if sys.platform in ("win32", "darwin"):
        return True
    return bool(os.environ.get("DISPLAY"))


_size_check = number(1, MAX_RENDER_SIZE, integer=True)


def check_render_size(name: str, value: Any) -> int:
    """``render_width`` / ``render_height``: an integer number of pixels in
    [1, :data:`MAX_RENDER_SIZE`] (``ValueError`` naming it and the value otherwise)."""
    return int(_size_check(name, value))


@documented
@dataclass(frozen=True)
class Camera:
    """Where the camera looks from (``camera=`` of ``gym.make``: a :class:`Camera` or a dict of
    some of its fields). The default frames the PUMA 560 and the UR5 around their home pose.
    In ``"human"`` mode it is the GUI's initial camera."""

    distance: float = knob(1.5, "m", "distance from the target", number(0.0, None, lo_open=True))
    yaw: float = knob(50.0, "deg", "rotation about the world z axis", number())
    pitch: float = knob(-20.0, "deg", "elevation (negative: looking down)", number(-90.0, 90.0))
    target: tuple[float, float, float] = knob(
        (0.2, 0.0, -0.1), "m (world frame)", "the point looked at", vector(3))
    fov: float = knob(60.0, "deg", "vertical field of view",
                      number(0.0, 180.0, lo_open=True, hi_open=True))

    def __post_init__(self) -> None:
        check_fields(self)

    @classmethod
    def from_value(cls, value: Camera | Mapping[str, Any] | None) -> Camera:
        """``None`` (the default camera), a :class:`Camera` or a mapping of its fields."""
        if value is None:
            return cls()
        if isinstance(value, cls):
            return value
        if not isinstance(value, Mapping):
            raise ValueError(f"camera must be a Camera or a dict of its fields, got {value!r}")
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(value) - names)
        if unknown:
            raise ValueError(f"unknown camera field(s) {unknown}; valid: {sorted(names)}")
        return cls(**value)


class SceneRenderer:
    """Frames of one PyBullet world (TinyRenderer, headless) and its reference marker.

    Args:
        client: the env's PyBullet client.
        robot: the robot (its URDF gives the marker's forward kinematics, its ``tool_link``
            the point marked).
        width, height: frame size, pixels. camera: the :class:`Camera`.
        marker: whether to show the reference marker.
    """

    def __init__(self, client: int, robot: RobotSpec, width: int, height: int,
                 camera: Camera, marker: bool) -> None:
        self.client, self.robot = client, robot
        self.width, self.height, self.camera, self.marker = width, height, camera, marker
        self.view = pb.computeViewMatrixFromYawPitchRoll(
            cameraTargetPosition=list(camera.target), distance=camera.distance,
            yaw=camera.yaw, pitch=camera.pitch, roll=0.0, upAxisIndex=2, physicsClientId=client)
        self.proj = pb.computeProjectionMatrixFOV(
            fov=camera.fov, aspect=width / height, nearVal=0.05, farVal=10.0,
            physicsClientId=client)
        self._fk: tuple[Any, Any, int] | None = None  # Pinocchio model, data, tool frame
        self._body = -1  # the marker's body in the current world (-1: none yet)

    def world_reset(self) -> None:
        """The world was rebuilt (``resetSimulation``): the marker body is gone."""
        self._body = -1

    def tool_position(self, q: np.ndarray) -> np.ndarray:
        """World position (m) of the tool link at joint positions ``q`` (rad), from the URDF's
        kinematics (the same for the nominal and the true plant: mismatch changes masses)."""
        import pinocchio as pin

        if self._fk is None:
            model = pin.buildModelFromUrdf(self.robot.urdf_path)
            self._fk = (model, model.createData(), model.getFrameId(self.robot.tool_link))
        model, data, frame = self._fk
        pin.framesForwardKinematics(model, data, np.asarray(q, dtype=float))
        return np.array(data.oMf[frame].translation)

    def place_marker(self, q_ref: np.ndarray) -> None:
        """Show the marker at the tool position of ``q_ref`` (created on first use per world)."""
        if not self.marker:
            return
        pos = self.tool_position(q_ref).tolist()
        c = self.client
        if self._body < 0:
            shape = pb.createVisualShape(pb.GEOM_SPHERE, radius=MARKER_RADIUS,
                                         rgbaColor=list(MARKER_RGBA), physicsClientId=c)
            self._body = pb.createMultiBody(baseMass=0.0, baseCollisionShapeIndex=-1,
                                            baseVisualShapeIndex=shape, basePosition=pos,
                                            physicsClientId=c)
        else:
            pb.resetBasePositionAndOrientation(self._body, pos, [0.0, 0.0, 0.0, 1.0],
                                               physicsClientId=c)

    def frame(self) -> np.ndarray:
        """The current image, ``(height, width, 3)`` uint8."""
        _, _, rgba, _, _ = pb.getCameraImage(self.width, self.height, self.view, self.proj,
                                             renderer=pb.ER_TINY_RENDERER,
                                             physicsClientId=self.client)
        img = np.asarray(rgba, dtype=np.uint8).reshape(self.height, self.width, 4)
        return np.ascontiguousarray(img[:, :, :3])

    def aim_gui(self) -> None:
        """Point the GUI's camera (``render_mode="human"``) like this camera."""
        cam = self.camera
        pb.resetDebugVisualizerCamera(cameraDistance=cam.distance, cameraYaw=cam.yaw,
                                      cameraPitch=cam.pitch,
                                      cameraTargetPosition=list(cam.target),
                                      physicsClientId=self.client)
