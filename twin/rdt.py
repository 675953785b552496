"""Robot-centric digital twin (RDT): kinematics of the MiroSurge-style arm and instrument.

The RDT tracks a commanded TCP pose at 1 kHz with a differential inverse kinematics on Pinocchio
while the instrument shaft keeps passing through the trocar point (paper 001, Section 3.1, after
Siciliano and Khatib 2008). The augmented task is

    v_a = [v_tcp; w_tcp; v_trocar]       (8 rows)

with v_tcp, w_tcp the TCP's linear and angular velocity in world axes, and v_trocar the lateral
velocity (along the shaft frame's x and y axes) of the shaft point that coincides with the trocar.
Its Jacobian J_a (8 x 9, the gripper jaws excluded) maps the nine motion joints to v_a; the one
redundant degree of freedom (the elbow) is resolved in the null space by a pull toward the rest
posture (the one found by `reset`), which keeps the elbow bent and the joints away from their limits.

Legend: every Jacobian is expressed in world axes at its point (Pinocchio LOCAL_WORLD_ALIGNED), rows
[linear; angular], except J_world, Pinocchio's data.J, which is taken at the world origin (the twist
of each joint's body there). Wrenches are [f; m] in world axes, m about the point of application. q [rad].
J_a, its factor and eq. (1) are built from J_world in :mod:`twinscope.twin.ik_kernel`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from twinscope.twin import ik_kernel
from twinscope.twin.errors import (
    AssetError,
    InvalidCommandError,
    TargetBehindTrocarError,
    TwinscopeError,
    UnknownNameError,
    UnreachableTargetError,
)
from twinscope.twin.scene import Scene

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@dataclass(frozen=True, kw_only=True)
class IkSettings:
    """Parameters of the differential inverse kinematics."""

    dt: float = 0.001  # tick period [s]
    damping_max: float = 0.02  # largest damping lambda of the damped least squares
    manipulability_threshold: float = 2e-5  # sqrt(det(J_a J_a^T)) below which damping starts
    nullspace_gain: float = 2.0  # pull toward the rest posture in the null space [1/s]
    max_tcp_speed: float = 0.2  # a far target is approached at most this fast [m/s]
    max_tcp_angular_speed: float = 2.0  # [rad/s]
    reset_max_iterations: int = 600
    reset_max_joint_step: float = 0.05  # [rad] per iteration of the initial IK
    reset_tolerance: float = 1e-10  # [m] and [rad]

    def __post_init__(self) -> None:
        for name in ("dt", "manipulability_threshold", "reset_max_joint_step", "reset_tolerance", "max_tcp_speed", "max_tcp_angular_speed"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise TwinscopeError(f"IkSettings.{name} must be a positive finite number, got {value!r}")
        for name in ("damping_max", "nullspace_gain"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise TwinscopeError(f"IkSettings.{name} must be a finite number >= 0, got {value!r}")
        if self.reset_max_iterations < 1:
            raise TwinscopeError("IkSettings.reset_max_iterations must be >= 1")


class RdtState(NamedTuple):
    """What the RDT reports after each tick."""

    q: np.ndarray  # all joint positions, Pinocchio order [rad]
    T_world_tcp: np.ndarray  # 4x4 TCP pose reached
    gripper_angle: float  # opening angle between the jaws [rad]
    rcm_error: float  # distance of the trocar point from the shaft axis [m]
    tcp_position_error: float  # |commanded - reached| TCP position [m]
    tcp_orientation_error: float  # angle between commanded and reached TCP orientation [rad]
    velocity_limited: bool  # joint velocities were scaled down to their limits this tick
    position_limited: bool  # a joint was held at a position limit this tick
    gripper_limited: bool  # the commanded gripper angle was outside its range and was clamped
    damped: bool  # near a singularity: the damped least squares traded accuracy for bounded motion
    insertion_limited: bool  # the target was deeper than the instrument reaches and was pulled back

    @property
    def limited(self) -> bool:
        """True when the commanded motion could not be followed exactly (best-effort motion)."""
        return self.velocity_limited or self.position_limited or self.gripper_limited or self.insertion_limited


class WrenchMapping(NamedTuple):
    """What a compiled eq. (1) mapping reads (:func:`ik_kernel.add_joint_torques`, :func:`ik_kernel.task_wrench`).

    Both are views the RDT updates in place at every posture, so they are fetched once.
    """

    J_world: np.ndarray  # Pinocchio's data.J (6 x nv): world axes, at the world origin, rows [v; w]
    ik: np.ndarray  # the IK's record (ik_kernel.IK, one element): J_a, its factor, the manipulability


def skew(v: np.ndarray) -> np.ndarray:
    """Matrix of the cross product: skew(a) @ b = a x b."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


class RobotTwin:
    """The robot-centric twin: joint state, forward and differential inverse kinematics."""

    def __init__(self, scene: Scene, settings: IkSettings | None = None) -> None:
        self.scene = scene
        self.settings = settings or IkSettings()
        urdf = scene.robot.urdf_path
        try:
            model = pin.buildModelFromUrdf(str(urdf))
        except (RuntimeError, ValueError, OSError) as exc:
            raise AssetError(f"robot description {urdf} could not be read: {exc}") from exc
        self._place_base(model, scene.robot.T_world_base)
        self.model = model
        self.data = model.createData()

        joint_names = [str(n) for n in model.names[1:]]
        for name in joint_names:
            joint = model.joints[model.getJointId(name)]
            if joint.nq != 1 or joint.nv != 1:
                raise AssetError(f"{urdf.name}: joint {name!r} is not a 1-DoF joint; only revolute joints are supported")
        self.joint_names = tuple(joint_names)
        self._joint_index = {name: model.joints[model.getJointId(name)].idx_q for name in joint_names}
        jaws = [n for n in ("jaw_upper", "jaw_lower") if n in self._joint_index]
        if len(jaws) != 2:
            raise AssetError(f"{urdf.name}: the gripper needs joints 'jaw_upper' and 'jaw_lower'; joints are: {', '.join(joint_names)}")
        self._jaw_upper = self._joint_index["jaw_upper"]
        self._jaw_lower = self._joint_index["jaw_lower"]
        self.motion_joint_names = tuple(n for n in joint_names if n not in jaws)
        active = np.array([self._joint_index[n] for n in self.motion_joint_names])
        if np.array_equal(active, np.arange(active[0], active[0] + active.size)):
            self._active: slice | np.ndarray = slice(int(active[0]), int(active[-1]) + 1)
        else:
            self._active = active
        if active.size != 9:
            raise AssetError(f"{urdf.name}: expected 9 motion joints (7 arm + 2 wrist), found {active.size}")

        self._frame_ids = {str(f.name): i for i, f in enumerate(model.frames)}
        self._tcp_id = self.frame_id(scene.robot.tcp_frame)
        self._shaft_id = self.frame_id(scene.robot.shaft_frame)
        self.poi_names = scene.robot.pois
        for name in self.poi_names:
            self.frame_id(name)

        self._joint_ids = tuple(model.getJointId(name) for name in self.motion_joint_names)
        for name, joint_id in zip(self.motion_joint_names, self._joint_ids, strict=True):
            if model.joints[joint_id].idx_v != self._joint_index[name]:
                raise AssetError(f"{urdf.name}: joint {name!r} has different position and velocity indices")
        lower = model.lowerPositionLimit.copy()
        upper = model.upperPositionLimit.copy()
        self._q_lower = lower[self._active]
        self._q_upper = upper[self._active]
        velocity = model.velocityLimit[self._active]
        if not np.all(velocity > 0.0):
            raise AssetError(f"{urdf.name}: every motion joint needs a positive velocity limit")
        # Opening angle [rad] = jaw_upper - jaw_lower, the jaws moving symmetrically.
        self.gripper_range = (float(2.0 * lower[self._jaw_upper]), float(2.0 * upper[self._jaw_upper]))

        self._r_trocar = np.array(scene.trocar.position)
        self._trocar_axis = np.array(scene.trocar.axis)
        self._trocar_depth_offset = float(self._r_trocar @ self._trocar_axis)
        self._trocar_axis_floats = tuple(self._trocar_axis.tolist())
        # Deepest TCP target along the trocar axis: the whole shaft inserted, wrist straight.
        pin.framesForwardKinematics(model, self.data, pin.neutral(model))
        origin = {
            name: self.data.oMf[self.frame_id(name)].translation for name in (scene.robot.shaft_frame, "shaft_tip", scene.robot.tcp_frame)
        }
        self.shaft_length = float(np.linalg.norm(origin["shaft_tip"] - origin[scene.robot.shaft_frame]))
        tip_to_tcp = float(np.linalg.norm(origin[scene.robot.tcp_frame] - origin["shaft_tip"]))
        self.max_tcp_depth = self.shaft_length + tip_to_tcp
        self._J_world = self.data.J  # 6 x nv, world axes at the world origin; computeJointJacobians updates it in place
        self._supports: dict[str, np.ndarray] = {}
        self._limit_row_weights = np.array([1.0, 1.0, 1.0, 0.05, 0.05, 0.05, 100.0, 100.0])  # trocar over TCP
        self._report_error = np.empty(ik_kernel.TASK_ROWS)

        # The IK's record (ik_kernel.IK), and views of the fields Python reads and writes.
        settings = self.settings
        span = self._q_upper - self._q_lower
        self._ik = np.zeros(1, ik_kernel.IK)
        ik = self._ik[0]
        ik["columns"] = active
        ik["tcp_support"] = self.joint_support(scene.robot.tcp_frame)
        ik["shaft_support"] = self.joint_support(scene.robot.shaft_frame)
        ik["r_trocar"] = self._r_trocar
        ik["q_lower"], ik["q_upper"] = self._q_lower, self._q_upper
        ik["inv_step_limit"] = 1.0 / (velocity * settings.dt)
        # Null-space pull toward the rest posture, each joint weighted by its range (narrow ranges pull harder).
        ik["pull"] = (-settings.nullspace_gain * settings.dt) * (span.min() / span) ** 2
        ik["q_rest"] = 0.5 * (self._q_lower + self._q_upper)
        ik["max_tcp_step_sq"] = (settings.max_tcp_speed * settings.dt) ** 2
        ik["max_rotation_step_sq"] = (settings.max_tcp_angular_speed * settings.dt) ** 2
        ik["damping_max"] = settings.damping_max
        ik["manipulability_threshold"] = settings.manipulability_threshold
        self._Ja = self._ik["J_a"][0]
        self._trocar_in_shaft = self._ik["trocar_in_shaft"][0]
        self._task_error = self._ik["task_error"][0]
        self._dq = self._ik["dq"][0]
        self._q_next = self._ik["q_next"][0]
        self._q_rest = self._ik["q_rest"][0]
        self._inv_step_limit = self._ik["inv_step_limit"][0]
        self._pull = self._ik["pull"][0]

        self.q = pin.neutral(model)
        self.reset()

    # ------------------------------------------------------------------ set-up
    @staticmethod
    def _place_base(model: pin.Model, T_world_base: np.ndarray) -> None:
        """Move everything attached to the universe so the robot base sits at T_world_base."""
        base = pin.SE3(T_world_base[:3, :3], T_world_base[:3, 3])
        for joint_id in range(1, model.njoints):
            if model.parents[joint_id] == 0:
                model.jointPlacements[joint_id] = base * model.jointPlacements[joint_id]
        for frame in model.frames:
            if frame.parentJoint == 0 and frame.name != "universe":
                frame.placement = base * frame.placement

    def frame_id(self, name: str) -> int:
        try:
            return self._frame_ids[name]
        except KeyError:
            raise UnknownNameError("frame", name, sorted(self._frame_ids)) from None

    def joint_support(self, frame: str) -> np.ndarray:
        """Which of the motion joints (in motion_joint_names order) move the frame's body: a read-only bool array."""
        support = self._supports.get(frame)
        if support is None:
            supporting = set(self.model.supports[self.model.frames[self.frame_id(frame)].parentJoint])
            support = np.array([joint_id in supporting for joint_id in self._joint_ids])
            support.flags.writeable = False
            self._supports[frame] = support
        return support

    def reset(self, T_world_tcp: np.ndarray | None = None, gripper_angle: float | None = None) -> RdtState:
        """Solve for a posture at T_world_tcp (default: the scene's start pose) from the seed posture."""
        T = self.scene.start.T_world_tcp if T_world_tcp is None else np.asarray(T_world_tcp, dtype=float)
        angle = self.scene.start.gripper_angle if gripper_angle is None else float(gripper_angle)
        depth = self._check_command(T, angle)
        if depth > self.max_tcp_depth:
            raise UnreachableTargetError(
                f"TCP target {np.round(T[:3, 3], 4).tolist()} is {depth * 1e3:.0f} mm past the trocar; "
                f"the instrument reaches {self.max_tcp_depth * 1e3:.0f} mm"
            )
        q = pin.neutral(self.model)
        for name, value in self.scene.robot.seed_joint_positions.items():
            if name not in self._joint_index:
                raise UnknownNameError("joint", name, list(self.motion_joint_names))
            q[self._joint_index[name]] = value
        self.q = q
        self._set_gripper(angle)
        self._update_kinematics()
        settings = self.settings
        T_des = np.array(T)
        for _ in range(settings.reset_max_iterations):
            dq, task_error = self._solve(T_des, nullspace=False)
            error_norm = float(np.linalg.norm(task_error))
            if error_norm < settings.reset_tolerance:
                break
            largest = float(np.max(np.abs(dq)))
            if largest > settings.reset_max_joint_step:
                dq *= settings.reset_max_joint_step / largest
            self.q[self._active] = np.clip(self.q[self._active] + dq, self._q_lower, self._q_upper)
            self._update_kinematics()
        else:
            raise UnreachableTargetError(
                f"no posture reaches the TCP target {np.round(T_des[:3, 3], 4).tolist()} through the trocar "
                f"{self._r_trocar.tolist()} (residual {error_norm:.3g}) within the joint limits"
            )
        insertion = float(self._trocar_in_shaft[2])
        if not 0.0 < insertion < self.shaft_length:
            raise UnreachableTargetError(
                f"the posture found for TCP target {np.round(T_des[:3, 3], 4).tolist()} has the trocar {insertion * 1e3:.0f} mm "
                f"along a {self.shaft_length * 1e3:.0f} mm shaft: the shaft does not pass through the trocar"
            )
        self._q_rest[:] = self.q[self._active]
        return self._report(T_des, False, False, False, False)

    # ------------------------------------------------------------------ the tick
    def step(self, T_world_tcp: np.ndarray, gripper_angle: float) -> RdtState:
        """Track the commanded TCP pose for one tick; joint position and velocity limits are respected.

        An unreachable command gives a best-effort motion flagged in the returned state; non-finite
        commands and targets outside the patient raise.
        """
        T_des = np.asarray(T_world_tcp, dtype=float)
        depth = self._check_command(T_des, gripper_angle)
        insertion_limited = depth > self.max_tcp_depth
        if insertion_limited:
            T_des = T_des.copy()
            T_des[:3, 3] -= (depth - self.max_tcp_depth) * self._trocar_axis
        limited = ik_kernel.tick(self._ik, T_des, self._T_world_tcp, self.q)
        if limited == ik_kernel.UNSOLVED:
            self._singular_step(nullspace=True)
            limited = ik_kernel.limit_step(self._ik, self.q)
        velocity_limited, position_limited = bool(limited & ik_kernel.VELOCITY_LIMITED), bool(limited & ik_kernel.POSITION_LIMITED)
        clipped = self._q_next
        if position_limited:
            clipped = self._q_at_limits(clipped)
        self.q[self._active] = clipped
        gripper_limited = self._set_gripper(gripper_angle)
        self._update_kinematics()
        return self._report(T_des, velocity_limited, position_limited, gripper_limited, insertion_limited)

    def _q_at_limits(self, q_clipped: np.ndarray) -> np.ndarray:
        """Joints at a limit stay there; the others take up the task, the trocar rows first.

        Re-solves the tick's task (J_a and error of this tick) with the limited joints' columns
        removed, rows weighted so that, when too few joints remain, the shaft stays through the
        trocar and the TCP gives way.
        """
        q_now = self.q[self._active]
        locked = (q_clipped <= self._q_lower) | (q_clipped >= self._q_upper)
        dq_locked = np.where(locked, q_clipped - q_now, 0.0)
        J_a = self._Ja
        residual = self._task_error - J_a.dot(dq_locked)
        J_free = np.where(locked[None, :], 0.0, J_a)
        weights = self._limit_row_weights
        dq_free = np.linalg.lstsq(weights[:, None] * J_free, weights * residual, rcond=1e-9)[0]
        ratio = float((np.abs(dq_free) * self._inv_step_limit).max())
        if ratio > 1.0:
            dq_free /= ratio
        q_new = q_now + dq_locked + np.where(locked, 0.0, dq_free)
        return np.minimum(np.maximum(q_new, self._q_lower), self._q_upper)

    def _check_command(self, T_world_tcp: np.ndarray, gripper_angle: float) -> float:
        """Reject malformed commands and targets outside the patient; returns the TCP depth [m]."""
        if T_world_tcp.shape != (4, 4):
            raise InvalidCommandError(f"TCP command must be a 4x4 homogeneous transform, got shape {T_world_tcp.shape}")
        values = T_world_tcp.ravel().tolist()
        if not (math.isfinite(sum(values)) and math.isfinite(gripper_angle)):
            raise InvalidCommandError("TCP command or gripper angle contains NaN or inf")
        ax, ay, az = self._trocar_axis_floats
        depth = values[3] * ax + values[7] * ay + values[11] * az - self._trocar_depth_offset
        if depth < self.scene.trocar.min_tcp_depth:
            raise TargetBehindTrocarError(
                f"TCP target {np.round(T_world_tcp[:3, 3], 4).tolist()} is {depth * 1e3:.1f} mm past the trocar; "
                f"it must be at least {self.scene.trocar.min_tcp_depth * 1e3:.1f} mm inside the patient"
            )
        return depth

    def _set_gripper(self, angle: float) -> bool:
        low, high = self.gripper_range
        clamped = min(max(angle, low), high)
        self.q[self._jaw_upper] = 0.5 * clamped
        self.q[self._jaw_lower] = -0.5 * clamped
        self._gripper_angle = clamped
        return clamped != angle

    def _solve(self, T_des: np.ndarray, *, nullspace: bool) -> tuple[np.ndarray, np.ndarray]:
        """One damped-least-squares step of the augmented task from the current (cached) kinematics.

        dq = J_a^T (J_a J_a^T + lambda^2 I)^-1 (e - J_a z) + z, with z the null-space pull (zero for
        `nullspace=False`); lambda grows from 0 as the manipulability sqrt(det(J_a J_a^T)) falls below
        its threshold. With the pull, a far target moves the TCP at most at the task speed limits
        while the trocar error is corrected in full (scaling the whole joint step down instead would
        scale the trocar's correction with it and let the shaft drift off the trocar). Returns dq
        [rad] of the motion joints and the task error e. The tick does the same in one kernel call
        (``ik_kernel.tick``), joint limits included.
        """
        ik_kernel.task_error(self._ik, T_des, self._T_world_tcp, self._task_error)
        if not ik_kernel.ik_step(self._ik, self.q, nullspace):
            self._singular_step(nullspace)
        return self._dq, self._task_error

    def _singular_step(self, nullspace: bool) -> None:
        """The least-squares step into self._dq where J_a J_a^T has no factor (damping_max = 0 at an exact singularity)."""
        J_a, task_error = self._Ja, self._task_error
        z = self._pull * (self.q[self._active] - self._q_rest) if nullspace else np.zeros(J_a.shape[1])
        self._dq[:] = J_a.T.dot(np.linalg.lstsq(J_a.dot(J_a.T), task_error - J_a.dot(z), rcond=None)[0]) + z

    def _update_kinematics(self) -> None:
        """Forward kinematics, Jacobians, J_a and the Cholesky factor of J_a J_a^T at self.q.

        Computed once per posture and shared by the next tick's IK and by every eq. (1) mapping at
        this posture (the fixtures map their wrenches between two IK ticks).
        """
        model, data = self.model, self.data
        pin.computeJointJacobians(model, data, self.q)
        T_world_tcp = pin.updateFramePlacement(model, data, self._tcp_id).homogeneous
        T_world_tcp.flags.writeable = False  # handed out in the RdtState of this posture
        self._T_world_tcp = T_world_tcp
        self._frame_poses = {self.scene.robot.tcp_frame: T_world_tcp}  # the poses of this posture read so far
        T_world_shaft = pin.updateFramePlacement(model, data, self._shaft_id).homogeneous
        T_world_shaft.flags.writeable = False
        self._frame_poses[self.scene.robot.shaft_frame] = T_world_shaft
        # J_a, its factor and the damping; the trocar point in shaft coordinates ((x, y): its offset from the shaft axis).
        self._manipulability = ik_kernel.update_posture(self._ik, self._J_world, T_world_tcp, T_world_shaft)
        self._damped = self._manipulability < self.settings.manipulability_threshold

    def _report(
        self,
        T_des: np.ndarray,
        velocity_limited: bool,
        position_limited: bool,
        gripper_limited: bool,
        insertion_limited: bool,
    ) -> RdtState:
        error = self._report_error
        ik_kernel.task_error(self._ik, T_des, self._T_world_tcp, error)
        e0, e1, e2, e3, e4, e5, e6, e7 = error.tolist()
        return RdtState(
            q=self.q.copy(),
            T_world_tcp=self._T_world_tcp,
            gripper_angle=self._gripper_angle,
            rcm_error=math.hypot(e6, e7),
            tcp_position_error=math.sqrt(e0 * e0 + e1 * e1 + e2 * e2),
            tcp_orientation_error=math.sqrt(e3 * e3 + e4 * e4 + e5 * e5),
            velocity_limited=velocity_limited,
            position_limited=position_limited,
            gripper_limited=gripper_limited,
            damped=self._damped,
            insertion_limited=insertion_limited,
        )

    # ------------------------------------------------------------------ queries
    @property
    def motion_joint_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper position limits [rad] of the motion joints (motion_joint_names order), read-only."""
        lower, upper = self._q_lower.view(), self._q_upper.view()
        lower.flags.writeable = upper.flags.writeable = False
        return lower, upper

    @property
    def trocar_insertion(self) -> float:
        """Where the trocar lies along the shaft from its base [m]: the shaft passes through it while 0 < this < shaft_length."""
        return float(self._trocar_in_shaft[2])

    @property
    def manipulability(self) -> float:
        """sqrt(det(J_a J_a^T)) at the current posture; the IK damps its steps below IkSettings.manipulability_threshold."""
        return self._manipulability

    @property
    def T_world_trocar(self) -> np.ndarray:
        """Trocar frame: origin at the trocar point, z along the scene's trocar axis (into the patient)."""
        z = self._trocar_axis
        helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        x = np.cross(helper, z)
        x /= np.linalg.norm(x)
        T = np.eye(4)
        T[:3, :3] = np.column_stack([x, np.cross(z, x), z])
        T[:3, 3] = self._r_trocar
        return T

    def frame_pose(self, name: str) -> np.ndarray:
        """4x4 pose of a robot frame in world at the current joint positions.

        Read-only: one array serves every reader until the posture changes.
        """
        T = self._frame_poses.get(name)
        if T is None:
            T = pin.updateFramePlacement(self.model, self.data, self.frame_id(name)).homogeneous
            T.flags.writeable = False
            self._frame_poses[name] = T
        return T

    def poi_poses(self) -> dict[str, np.ndarray]:
        """Poses of the points of interest along the instrument (TCP, wrist, shaft points)."""
        return {name: self.frame_pose(name) for name in self.poi_names}

    def point_jacobian(self, frame: str, point_world: np.ndarray | None = None) -> np.ndarray:
        """6 x 9 Jacobian of a point rigidly attached to a frame (default: the frame origin), world axes."""
        frame_index = self.frame_id(frame)
        J = pin.getFrameJacobian(self.model, self.data, frame_index, _LWA)[:, self._active]
        if point_world is None:
            return J
        offset = np.asarray(point_world, dtype=float) - self.data.oMf[frame_index].translation
        J_point = J.copy()
        J_point[:3] -= skew(offset) @ J[3:]
        return J_point

    def augmented_jacobian(self) -> np.ndarray:
        """J_a (8 x 9) at the current joint positions: rows [v_tcp; w_tcp; v_trocar (shaft x, y)]."""
        return self._Ja.copy()

    def wrench_mapping(self) -> WrenchMapping:
        """The arrays eq. (1) reads, for a compiled caller (the fixture pipeline); see :meth:`map_wrenches_to_tcp`."""
        return WrenchMapping(J_world=self._J_world, ik=self._ik)

    def map_wrench_to_tcp(self, frame: str, wrench: np.ndarray, point_world: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Paper 001 eq. (1): (w_tcp; w_trocar) = J_a^{+T} J_poi^T w_poi.

        wrench: [f; m] acting at a point of the robot (a frame origin, or point_world on that frame's
        body), world axes [N, N m]. Returns the equivalent TCP wrench [f; m] (moment about the TCP,
        world axes) and the trocar force [N] along the shaft frame's x and y axes acting on the
        shaft at the trocar point (the trocar's reaction is its negative).
        """
        return self.map_wrenches_to_tcp([(frame, wrench, point_world)])

    def map_wrenches_to_tcp(
        self, applied: Sequence[tuple[str, np.ndarray, Sequence[float] | np.ndarray | None]]
    ) -> tuple[np.ndarray, np.ndarray]:
        """Eq. (1) for several wrenches at once, each (frame, [f; m], point_world or None); their sum.

        The wrenches become joint torques of the motion joints, tau = sum J_poi^T w_poi (from Pinocchio's
        spatial Jacobian data.J and each frame's joint support, :func:`ik_kernel.add_joint_torques`),
        and (w_tcp; w_trocar) = (J_a J_a^T)^{-1} J_a tau (:func:`ik_kernel.task_wrench`), with J_a and
        the Cholesky factor of J_a J_a^T those computed once per posture by the kinematics update. The
        fixture pipeline's kernel calls the same two functions on the same record.
        """
        tau = np.zeros(ik_kernel.MOTION_JOINTS)
        for frame, wrench, point_world in applied:
            w = np.asarray(wrench, dtype=float)
            if w.shape != (6,) or not math.isfinite(sum(w.tolist())):
                raise InvalidCommandError(f"wrench at {frame!r} must be 6 finite numbers [f; m], got {w!r}")
            support = self.joint_support(frame)
            px, py, pz = self.frame_pose(frame)[:3, 3].tolist() if point_world is None else map(float, point_world)
            ik_kernel.add_joint_torques(self._ik, self._J_world, support, px, py, pz, np.ascontiguousarray(w), tau)
        w_a = np.empty(ik_kernel.TASK_ROWS)
        if not ik_kernel.task_wrench(self._ik, tau, w_a):
            raise TwinscopeError("the augmented Jacobian is singular here: eq. (1) has no unique mapping")
        return w_a[:6], w_a[6:]
