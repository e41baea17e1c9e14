"""``pushgrasp real check``, ``calibrate`` and ``run``: the policy on a UR arm, a Robotiq 2F-85 and a RealSense
(``pip install -e '.[real]'``), or with ``--fake-hardware`` on the fakes of all three over a simulated table
(the same protocols: a rehearsal, and what CI runs). ``docs/REAL_ROBOT.md`` walks through both."""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
from collections.abc import Callable, Iterator
from dataclasses import fields, replace
from pathlib import Path
from typing import Any

from pushgrasp.checks import is_number, positive_int_arg
from pushgrasp.io import INTERRUPTED, atomic_write_json, check_writable
from pushgrasp.numerics import add_precision_argument
from pushgrasp.perception.depth_filter import DEPTH_FILTERS
from pushgrasp.sim.appearance import TABLES


def add_real_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``pushgrasp real`` and its subcommands."""
    parser = subparsers.add_parser(
        "real", help="the same policy on a real UR arm, Robotiq gripper and RealSense"
    )
    sub = parser.add_subparsers(dest="real_command", required=True)

    def devices(p: argparse.ArgumentParser) -> None:
        p.add_argument("--robot-ip", help="the arm controller's address (required unless --fake-hardware)")
        p.add_argument("--arm", type=_arm_name, default="ur",
                       help="the arm's driver, by name in pushgrasp.real.arms.ARMS (default ur)")  # fmt: skip
        p.add_argument("--gripper-host", help="where the Robotiq ASCII socket answers (default: --robot-ip)")
        p.add_argument("--camera-serial", help="the RealSense to use (default: the only one connected)")
        p.add_argument("--cell", type=Path, help="JSON: safety box, table height, home and bin poses, speeds")
        p.add_argument("--fake-hardware", action="store_true",
                       help="rehearse on fake devices over a simulated table of --objects blocks (no hardware)")  # fmt: skip
        p.add_argument("--fake-table", choices=tuple(TABLES), default="grey",
                       help="the fake cell's table: the simulator's grey (default) or wood")  # fmt: skip

    check = sub.add_parser("check", help="connection, safety mode, remote control, gripper, camera stream")
    devices(check)
    check.add_argument("--unlock", action="store_true", help="unlock a protective stop (as the pendant does)")
    check.set_defaults(handler=cmd_check)

    calib = sub.add_parser("calibrate", help="fit the camera's pose from a checkerboard the arm carries")
    devices(calib)
    calib.add_argument("--out", type=Path, required=True, help="the calibration file to write (JSON)")
    calib.add_argument("--board-offset", type=float, nargs=3, metavar=("DX", "DY", "DZ"),
                       help="the board's centre corner from the tool point, metres, base axes with the tool at "
                            "yaw 0 (required on hardware; the fake board's by default)")  # fmt: skip
    calib.add_argument("--grid", type=positive_int_arg, nargs=3, default=[4, 4, 3], metavar=("NX", "NY", "NZ"),
                       help="board positions along x, y, z (default 4 4 3)")  # fmt: skip
    calib.add_argument("--max-rmse", type=float, default=0.005,
                       help="refuse a fit whose residual is over this, metres (default 0.005)")  # fmt: skip
    calib.add_argument("--dry-run", action="store_true", help="print every arm command; move nothing")
    calib.add_argument("--yes", action="store_true", help="skip the typed confirmation of the first motion")
    calib.set_defaults(handler=cmd_calibrate)

    run = sub.add_parser("run", help="clear the table with a policy, writing what evaluate writes")
    devices(run)
    who = run.add_mutually_exclusive_group(required=True)
    who.add_argument(
        "--checkpoint", type=Path, help="default (the shipped model), a run, a checkpoint or a .pt"
    )
    who.add_argument("--agent", help="a rule agent by name (heuristic, random)")
    run.add_argument(
        "--calibration", type=Path, help="from `pushgrasp real calibrate` (required on hardware)"
    )
    run.add_argument(
        "--objects", type=positive_int_arg, default=10, help="objects put on the table per trial"
    )
    run.add_argument("--trials", type=positive_int_arg, default=1)
    run.add_argument(
        "--depth-filter",
        choices=DEPTH_FILTERS,
        help="what each heightmap's depth goes through before the policy and the primitives (default: the "
        "model's, as pushgrasp export --depth-filter set it, else its training's; a rule agent: none)",
    )
    add_precision_argument(run)
    run.add_argument("--max-actions", type=positive_int_arg, default=30)
    run.add_argument("--out", type=Path, required=True,
                     help="directory: result.json, trial GIFs and Q-maps (a --dry-run writes nothing there)")  # fmt: skip
    run.add_argument(
        "--dry-run", action="store_true", help="print every arm and gripper command; move nothing"
    )
    run.add_argument("--yes", action="store_true", help="skip the typed confirmation of the first motion")
    run.add_argument("--seed", type=int, default=0, help="the policy's random stream (and the fake table's)")
    run.set_defaults(handler=cmd_run)
    return parser


def _arm_name(value: str) -> str:
    from pushgrasp.real.arms import ARMS

    if value not in ARMS:
        raise argparse.ArgumentTypeError(f"unknown arm {value!r}; expected one of {sorted(ARMS)}")
    return value


def _say(text: str) -> None:
    print(text, file=sys.stderr)


def _said(action: Any, obs: Any, reward: float, info: dict[str, Any]) -> None:
    """One line per action on stderr: what the arm did and what came of it."""
    what = "grasp" if action.primitive == 1 else "push"
    _say(f"{what} at row {action.row}, col {action.col}, rotation {action.rotation}: {info['reason']}"
         f"{', grasped' if info['grasp_success'] else ''}; {info['objects_left']} object(s) left")  # fmt: skip


def _device_errors() -> tuple[type[Exception], ...]:
    """What the devices, the calibration and the safety checks raise: each stops a command with its message."""
    from pushgrasp.real.arm import ArmError
    from pushgrasp.real.calibration import CalibrationError
    from pushgrasp.real.camera import CameraError
    from pushgrasp.real.robotiq import RobotiqError
    from pushgrasp.real.safety import UnsafeCommand

    return ArmError, CameraError, RobotiqError, CalibrationError, UnsafeCommand


@contextlib.contextmanager
def _stopping(devices: _Devices, command: str, interrupted: Callable[[], str]) -> Iterator[None]:
    """Close the devices however the work ends; on Ctrl-C (saying ``interrupted()``) or a device's error,
    first stop the arm where it is and say why, then exit with :data:`INTERRUPTED` or 1."""
    try:
        yield
    except KeyboardInterrupt:
        devices.arm.stop()
        print(f"pushgrasp real {command}: {interrupted()}", file=sys.stderr)
        raise SystemExit(INTERRUPTED) from None
    except _device_errors() as error:
        devices.arm.stop()
        print(f"pushgrasp real {command}: stopped: {error}", file=sys.stderr)
        raise SystemExit(1) from error
    finally:
        devices.close()


def _fail(command: str, message: str) -> int:
    print(f"pushgrasp real {command}: error: {message}", file=sys.stderr)
    return 2


def _cell_settings(path: Path | None) -> tuple[Any, Any]:
    """``(RealCellConfig, SafetyLimits)`` from ``--cell`` (keys: ``limits`` — SafetyLimits' fields —, ``home``,
    ``bin``, ``speed``, ``descend_speed``, ``push_speed``, ``lift_speed``), else the defaults."""
    from pushgrasp.real.cell import RealCellConfig
    from pushgrasp.real.safety import SafetyLimits

    if path is None:
        return RealCellConfig(), SafetyLimits()
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise ValueError(f"cannot read --cell {str(path)!r}: {error}") from error
    if not isinstance(data, dict) or not isinstance(data.get("limits", {}), dict):
        part = "the file" if not isinstance(data, dict) else "its 'limits'"
        raise ValueError(f"--cell {str(path)!r}: {part} must be a JSON object of settings")
    limit_keys = {f.name for f in fields(SafetyLimits)}
    cell_keys = {"home", "bin", "speed", "descend_speed", "push_speed", "lift_speed"}
    unknown = sorted(set(data) - cell_keys - {"limits"}) + sorted(set(data.get("limits", {})) - limit_keys)
    if unknown:
        raise ValueError(f"--cell {str(path)!r}: unknown keys {unknown}; expected limits ({sorted(limit_keys)}) "
                         f"and {sorted(cell_keys)}")  # fmt: skip
    limits = SafetyLimits(
        **{k: tuple(v) if isinstance(v, list) else v for k, v in data.get("limits", {}).items()}
    )
    cell = {k: tuple(v) if isinstance(v, list) else v for k, v in data.items() if k in cell_keys}
    for key, value in cell.items():
        where = f"--cell {str(path)!r}: {key!r}"
        if key in ("home", "bin"):
            if not (isinstance(value, tuple) and len(value) == 3 and all(map(is_number, value))):
                raise ValueError(f"{where} must be three numbers (x, y, z metres), got {value!r}")
        elif not is_number(value):
            raise ValueError(f"{where} must be a number (m/s), got {value!r}")
        elif not value > 0:
            raise ValueError(f"{where} must be > 0 m/s, got {value!r}")
    return RealCellConfig(**cell), limits


class _Devices:
    """The arm, gripper, camera and calibration a command uses: the hardware's, or the fake world's."""

    def __init__(
        self,
        args: argparse.Namespace,
        limits: Any,
        dry_run: bool,
        confirm: Any,
        objects: int = 10,
        board_offset: Any = None,
        calibration: Any = None,
    ) -> None:
        from pushgrasp.real.arms import make_arm
        from pushgrasp.real.camera import RealSenseCamera
        from pushgrasp.real.robotiq import RobotiqGripper

        self.world = None
        if args.fake_hardware:
            from pushgrasp.real.fakes.world import FakeWorld

            self.world = FakeWorld(
                objects, getattr(args, "seed", 0), board_offset=board_offset, table=args.fake_table
            )
            ip, driver, rs = "127.0.0.1", self.world.drivers[args.arm], self.world.realsense
            # the fake's fingers step the simulation before they answer: allow a busy machine time for it
            gripper_port = {"port": self.world.robotiq.port, "poll_seconds": 0.002, "timeout": 30.0}
        else:
            ip, driver, rs, gripper_port = args.robot_ip, None, None, {}
        self.arm = make_arm(args.arm, ip, limits, driver, dry_run=dry_run, confirm=confirm, report=_say)
        gripper_host = args.gripper_host or ip
        self.gripper = RobotiqGripper(gripper_host, dry_run=dry_run, report=_say, **gripper_port)
        self.camera = RealSenseCamera(serial=args.camera_serial, rs=rs)
        if calibration is not None:  # read and checked whole before any device was touched
            self.calibration = calibration
        elif self.world is not None:  # the fake world's exact one, for whichever arm drives it
            self.calibration = replace(self.world.calibration, robot_serial=self.arm.serial)
        else:  # on hardware `run` refuses to start without --calibration
            self.calibration = None

    def close(self) -> None:
        self.camera.close()
        self.gripper.close_connection()
        self.arm.close()
        if self.world is not None:
            self.world.close()


def cmd_check(args: argparse.Namespace) -> int:
    """Each device in turn, with what to fix when it fails."""
    if not args.fake_hardware and not args.robot_ip:
        return _fail("check", "--robot-ip is required (or --fake-hardware)")
    try:
        _, limits = _cell_settings(args.cell)
        devices = _Devices(args, limits, dry_run=True, confirm=None)  # check moves nothing but the gripper
    except (*_device_errors(), ValueError) as error:
        return _fail("check", str(error))
    ok = True
    try:
        arm = devices.arm
        if args.unlock:
            arm.unlock_protective_stop()
        for line, good in arm.status():
            print(f"arm: {line}")
            ok &= good
        devices.gripper.dry_run = False  # activation is the one motion check makes
        devices.gripper.activate()
        print(f"gripper: active, fingers at {1000 * devices.gripper.width():.1f} mm")
        rgb, depth = devices.camera.capture()
        k = devices.camera.intrinsics
        print(f"camera: RealSense {devices.camera.serial}, {rgb.shape[1]}×{rgb.shape[0]}, fx {k[0, 0]:.1f} fy "
              f"{k[1, 1]:.1f} cx {k[0, 2]:.1f} cy {k[1, 2]:.1f}, depth unit {devices.camera.depth_scale:g} m, "
              f"{100 * float((depth > 0).mean()):.0f} % of pixels with depth")  # fmt: skip
    except _device_errors() as error:
        print(f"pushgrasp real check: {error}", file=sys.stderr)
        ok = False
    finally:
        devices.close()
    print("ready" if ok else "not ready: fix the line above")
    return 0 if ok else 1


def cmd_calibrate(args: argparse.Namespace) -> int:
    """The board through the grid, the fit, and the calibration file (only when the fit is good)."""
    from pushgrasp.real.calibrate import CalibrationPlan, calibrate
    from pushgrasp.real.fakes.world import BOARD_OFFSET
    from pushgrasp.real.poses import top_down_pose

    if not args.fake_hardware and not args.robot_ip:
        return _fail("calibrate", "--robot-ip is required (or --fake-hardware)")
    if not args.fake_hardware and args.board_offset is None:
        return _fail("calibrate", "--board-offset DX DY DZ is required on hardware: measure the board's centre "
                     "from the tool point with the tool pointing down (docs/REAL_ROBOT.md, Calibration)")  # fmt: skip
    try:
        check_writable(args.out, "--out")
        cell_config, limits = _cell_settings(args.cell)
        plan = CalibrationPlan(
            tuple(args.board_offset or BOARD_OFFSET), tuple(args.grid), max_rmse=args.max_rmse
        )
    except ValueError as error:
        return _fail("calibrate", str(error))
    confirm = None if args.yes else (lambda prompt: input(prompt).strip().lower() == "yes")
    errors = _device_errors()
    try:
        devices = _Devices(args, limits, args.dry_run, confirm, objects=0, board_offset=plan.board_offset)
    except errors as error:
        return _fail("calibrate", str(error))
    with _stopping(devices, "calibrate", lambda: "interrupted; the arm stopped; nothing was written"):
        result = calibrate(devices.arm, devices.camera, plan, cell_config.workspace, report=_say)
        devices.arm.move_l(top_down_pose(cell_config.home, 0.0), cell_config.speed)
    if result is None:
        return 0
    result.save(args.out)
    fitted = ", ".join(f"{v:.4f}" for v in result.board_offset)
    print(f"calibration: {result.points} poses, residual {1000 * result.rmse:.2f} mm, depth scale "
          f"{result.depth_scale:.4f}, board offset ({fitted}) m; wrote {args.out}")  # fmt: skip
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    """Trials on the real (or fake) cell through the evaluation's trial loop; ``result.json`` as evaluate's."""
    from pushgrasp.agents import make_policy
    from pushgrasp.evaluation.evaluate import run_trial, save_qmap_pictures
    from pushgrasp.evaluation.protocols import TrialSpec
    from pushgrasp.evaluation.qmaps import episode_gif
    from pushgrasp.evaluation.report import build_result
    from pushgrasp.geometry.workspace import Workspace, resolution_for_shape
    from pushgrasp.perception.depth_filter import NO_FILTER
    from pushgrasp.real.calibration import Calibration
    from pushgrasp.real.cell import RealWorkCell
    from pushgrasp.real.env import RealPushGraspEnv
    from pushgrasp.runs.loading import load_policy

    if not args.fake_hardware and not args.robot_ip:
        return _fail("run", "--robot-ip is required (or --fake-hardware)")
    if not args.fake_hardware and args.calibration is None:
        return _fail("run", "--calibration is required on hardware (pushgrasp real calibrate writes it)")
    try:  # every file and setting read and checked whole before a device is touched
        check_writable(args.out, "--out", directory=True)
        cell_config, limits = _cell_settings(args.cell)
        calibration = None if args.calibration is None else Calibration.load(args.calibration)
        depth_filter = args.depth_filter or NO_FILTER
        if args.checkpoint is not None:
            policy = load_policy(args.checkpoint, precision=args.precision)
            resolution = resolution_for_shape(policy.heightmap_shape)
            # the model's filter unless the command names one
            depth_filter = args.depth_filter or policy.env_defaults.get("depth_filter") or NO_FILTER
        else:
            resolution = 0.002
            policy = make_policy(args.agent, resolution=resolution)
        cell_config = replace(
            cell_config, workspace=Workspace(resolution=resolution), depth_filter=depth_filter
        )
    except ValueError as error:  # CalibrationError included
        return _fail("run", str(error))
    confirm = None if args.yes else (lambda prompt: input(prompt).strip().lower() == "yes")
    errors = _device_errors()
    try:
        devices = _Devices(args, limits, args.dry_run, confirm, calibration=calibration)
        devices.calibration.check(devices.arm.serial, devices.camera.serial)
        devices.gripper.activate()
        cell = RealWorkCell(devices.arm, devices.gripper, devices.camera, devices.calibration, cell_config)
        env = RealPushGraspEnv(
            cell, args.objects, args.max_actions, int(getattr(policy, "num_rotations", 16))
        )
    except errors as error:
        return _fail("run", str(error))
    out = Path(args.out)
    trials = []
    name = getattr(policy, "name", args.agent)

    def stopped() -> str:
        return f"interrupted; the arm stopped; {len(trials)} finished trial(s) in {out}"

    with _stopping(devices, "run", stopped):
        for index in range(args.trials):
            if index and devices.world is not None:
                devices.world.lay_table(args.seed + index)
            elif index and not args.yes:
                input(f"trial {index + 1}: put {args.objects} objects on the table, then press Enter ")
            frames, qmaps = [], []
            spec = TrialSpec(index, "real", {}, args.seed + index, args.seed + index)
            trials.append(run_trial(env, policy, spec, frames=frames, qmaps=qmaps, on_step=_said))
            t = trials[-1]
            if args.dry_run:  # nothing moved, so nothing was grasped: its figures are no result, and kept out
                print(f"trial {index + 1} (dry run): {t.actions} actions planned, nothing moved")
                continue
            episode_gif(frames, out / f"trial-{index:03d}.gif")
            if qmaps:
                save_qmap_pictures(qmaps, out / f"trial-{index:03d}-qmaps")
            protocol = "real" if depth_filter == NO_FILTER else f"real+{depth_filter}"  # as evaluate names it
            atomic_write_json(out / "result.json", build_result(protocol, name, args.checkpoint and str(args.checkpoint),
                                                                args.seed, trials))  # fmt: skip
            print(f"trial {index + 1}: {t.grasp_successes}/{t.grasp_attempts} grasps, {t.actions} actions, "
                  f"{'cleared' if t.cleared else 'not cleared'}")  # fmt: skip
    if args.dry_run:
        print(f"dry run: nothing written to {out} (a dry run's trials move nothing and score nothing)")
    else:
        print(f"wrote {out / 'result.json'}")
    return 0
