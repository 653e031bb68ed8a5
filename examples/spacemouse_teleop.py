#!/usr/bin/env python3
"""Teleoperate the daemon's robot along the path from a simulated SpaceMouse.

A client of a running daemon in teleoperation mode (`vfd run --mode teleop`): it reads
every state record (`Client.wait_state`), and about 60 times a second plays the
person's thumb on a SpaceMouse: it aims at the point of the path a little ahead of
the tip, turns that direction into the tool frame (the forward kinematics of the
measured joints, `Scene.fk(state.q_measured)`: the deflection is in the tool frame),
scales it to the preferred speed (a fraction of full deflection) and passes it
through the device (a little thumb noise; per-axis clamp to [-1, 1]; the driver's
dead zone; quantisation to the puck's ±350 counts; sample-and-hold at the update
rate), then sends it with `Client.servo_cv`. The virtual fixture does the rest: the
controller keeps the tip on its (registered) path and the shaft off the anatomy. At
the end of the path it releases the puck (zero deflection) and disables.

    target/release/vfd run --mode teleop --no-record --prefix vf/demo/ &
    python examples/spacemouse_teleop.py --prefix vf/demo/

Prints the time to the end of the path (daemon clock, from the first accepted
command), the tip error (the state's distance from the tip to the daemon's path),
the smallest clearance, and what held or limited the motion. Exit code 0 when the tip
reached the end.
"""

from __future__ import annotations

import argparse
import os
import math
import sys
import time
from collections import Counter
from pathlib import Path
from typing import List, Optional, Sequence

import numpy as np

import vfixtures

ROOT = Path(__file__).resolve().parents[1]
# Bundled scene names resolve in this project, from any working directory.
os.environ.setdefault("VF_ASSETS", str(ROOT / "assets"))


class SpaceMouse:
    """The device between the thumb and the wire: thumb noise, clamp to [-1, 1] per
    axis, dead zone (|x| < deadband reads 0), quantisation to 1/counts (a value that
    rounds into the dead zone moves to the first step outside it), and
    sample-and-hold at ``rate_hz``."""

    def __init__(
        self, rate_hz: float, deadband: float, counts: int, noise_rms: float, seed: int
    ) -> None:
        self.period_s = 1.0 / rate_hz
        self.deadband = deadband
        self.quantum = 1.0 / counts
        self.noise_rms = noise_rms
        self.rng = np.random.default_rng(seed)
        self.held = np.zeros(3)
        self.next_s = -math.inf

    def due(self, now_s: float) -> bool:
        """Whether the device reports a new sample at ``now_s`` (else it holds)."""
        if now_s < self.next_s:
            return False
        # Keep the phase; after a long gap, start again from now.
        self.next_s = max(self.next_s + self.period_s, now_s)
        return True

    def sample(self, thumb: np.ndarray) -> np.ndarray:
        x = np.asarray(thumb, dtype=float).copy()
        pressed = np.any(x != 0.0)
        if pressed and self.noise_rms > 0:
            x += self.rng.normal(0.0, self.noise_rms, 3)
        x = np.clip(x, -1.0, 1.0)
        q = np.round(x / self.quantum) * self.quantum
        live = np.abs(x) >= self.deadband
        first_step = math.ceil(self.deadband / self.quantum - 1e-9) * self.quantum
        q = np.where(live & (np.abs(q) < self.deadband), np.sign(x) * first_step, q)
        self.held = np.where(live, q, 0.0)
        return self.held


class Thumb:
    """Where the person pushes: toward the path point ``lookahead_m`` ahead of the
    tip's closest point, at ``speed`` of full deflection (slowing over the last
    ``slowdown_m``, never below ``min_speed``, so that the puck leaves the dead zone)."""

    def __init__(
        self, path: vfixtures.Path, lookahead_m: float, speed: float, slowdown_m: float,
        min_speed: float,
    ) -> None:
        self.path = path
        self.lookahead_m = lookahead_m
        self.speed = speed
        self.slowdown_m = slowdown_m
        self.min_speed = min_speed

    def deflection(self, tip_robot: np.ndarray, r_robot_tool: np.ndarray) -> np.ndarray:
        proj = self.path.closest(tip_robot)
        s = min(float(proj.arc_length_m) + self.lookahead_m, self.path.length_m)
        target = self.path.eval(float(self.path.parameter_at(s)))
        d_robot = target - tip_robot
        n = float(np.linalg.norm(d_robot))
        if n < 1e-9:
            return np.zeros(3)
        d_tool = r_robot_tool.T @ (d_robot / n)  # v_tool = R^T v_robot
        remaining = self.path.length_m - float(proj.arc_length_m)
        scale = min(1.0, remaining / self.slowdown_m) if self.slowdown_m > 0 else 1.0
        magnitude = max(self.min_speed, self.speed * scale)
        return np.asarray(np.clip(d_tool * magnitude, -1.0, 1.0), dtype=float)


def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--prefix", default=None, help="the daemon's service prefix "
                    "(default: the client's, vf/<URDF file stem>/)")
    ap.add_argument("--scene", default="nasal_phantom",
                    help="the daemon's scene file or bundled scene name")
    ap.add_argument("--time-limit", type=float, default=120.0, help="seconds to reach the end")
    ap.add_argument("--speed", type=float, default=0.6, help="fraction of full deflection")
    ap.add_argument("--lookahead-mm", type=float, default=2.0)
    ap.add_argument("--rate-hz", type=float, default=60.0, help="device report rate")
    ap.add_argument("--deadband", type=float, default=0.08)
    ap.add_argument("--noise", type=float, default=0.02, help="thumb noise RMS (deflection)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--attach-timeout", type=float, default=5.0)
    args = ap.parse_args(argv)

    scene = vfixtures.Scene.load(vfixtures.scene_file(args.scene))
    path = scene.path  # robot frame
    thumb = Thumb(path, args.lookahead_mm * 1e-3, args.speed, slowdown_m=3e-3, min_speed=0.15)
    mouse = SpaceMouse(args.rate_hz, args.deadband, 350, args.noise, args.seed)

    if args.prefix:
        client = vfixtures.Client(args.prefix, attach_timeout=args.attach_timeout,
                                  name="spacemouse_teleop")
    else:
        client = vfixtures.Client(attach_timeout=args.attach_timeout, name="spacemouse_teleop")
    errors: List[float] = []
    clearance = math.inf
    safety: Counter[str] = Counter()
    limiters: Counter[str] = Counter()
    holds: Counter[str] = Counter()
    sent = 0
    stalls = 0  # waits of 0.5 s without a new state
    reached = False
    t_first_ns: Optional[int] = None
    t_end_ns: Optional[int] = None
    t_last_ns: Optional[int] = None
    fk_gap_m = 0.0
    path_offset_m = 0.0
    state: Optional[vfixtures.State] = None
    try:
        state = client.wait_state(timeout=2.0)
        if state.mode != "teleop":
            print(f"the daemon is in {state.mode!r} mode; asking for teleop")
            try:
                client.set_mode("teleop")
            except vfixtures.RequestRejected as e:
                print(f"the daemon refused teleop ({e.reason}): start it with "
                      f"`vfd run --mode teleop`", file=sys.stderr)
                return 2
        if state.dof != scene.dof:
            print(f"the daemon's robot has {state.dof} joints, the scene {scene.dof}: "
                  f"pass the daemon's --scene", file=sys.stderr)
            return 2
        accepted0 = state.commands_accepted
        client.enable()
        print(f"{client.prefix}: enabled (client {client.client_id}); path {path.length_m * 1e3:.1f} mm, "
              f"teleop speed {scene.controller_settings.get('teleop_gain', float('nan')) * 1e3:g} "
              f"mm/s at full deflection; driving at {args.speed:g} of it")
        t0 = time.monotonic()
        silent = 0
        while True:
            now = time.monotonic() - t0
            if now > args.time_limit:
                print(f"time limit of {args.time_limit:g} s reached", file=sys.stderr)
                break
            try:
                state = client.wait_state(timeout=0.5)
                silent = 0
            except vfixtures.DaemonTimeout:
                # A starved daemon (no real-time priority on a busy machine): keep the
                # lease alive with the held deflection, give up after a few seconds.
                silent += 1
                stalls += 1
                if silent >= 10:
                    print("no state from the daemon for 5 s; giving up", file=sys.stderr)
                    break
                client.servo_cv(mouse.held)
                continue
            moving = state.commands_accepted > accepted0 and state.operating_state == "ENABLED"
            if moving:
                if t_first_ns is None:
                    t_first_ns = state.time_ns
                t_last_ns = state.time_ns
                if math.isfinite(state.tip_error_m):
                    errors.append(state.tip_error_m)
                clearance = min(clearance, state.min_clearance_m)
                safety[state.safety] += 1
                limiters[state.limiter] += 1
                if state.limiter == "Hold":
                    holds[state.hold] += 1
            if state.operating_state == "FAULT":
                print(f"the daemon faulted (safety {state.safety}, hold {state.hold})",
                      file=sys.stderr)
                break
            tip = np.asarray(state.tip_position)
            # The end of the daemon's (registered) path, as the person sees it on the
            # display: the tip's closest path point is the end (the daemon's criterion).
            if state.at_end and t_first_ns is not None:
                reached, t_end_ns = True, state.time_ns
                break
            if not mouse.due(now):
                continue
            pose = scene.fk(state.q_measured)  # the tool frame in the robot frame
            fk_gap_m = max(fk_gap_m, float(np.linalg.norm(pose[:3, 3] - tip)))
            if np.all(np.isfinite(state.path_point)):
                proj = path.closest(np.asarray(state.path_point))
                path_offset_m = max(path_offset_m, float(proj.distance_m))
            client.servo_cv(mouse.sample(thumb.deflection(tip, pose[:3, :3])))
            sent += 1
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
    finally:
        try:
            # Release the puck for a few device periods, then give the lease back.
            for _ in range(5):
                client.servo_cv(np.zeros(3))
                time.sleep(mouse.period_s)
            client.disable()
        except vfixtures.DaemonError as e:
            print(f"could not disable: {e}", file=sys.stderr)
        client.close()

    err = np.asarray(errors) * 1e3
    t_stop_ns = t_end_ns if t_end_ns is not None else t_last_ns
    drive_s = (t_stop_ns - t_first_ns) * 1e-9 if (t_stop_ns and t_first_ns) else math.nan
    progress = state.progress if state is not None else math.nan
    print(
        f"{'reached the end' if reached else 'did NOT reach the end'}: {drive_s:.2f} s "
        f"(daemon clock, from the first accepted command); progress {progress:.4f}\n"
        f"tip error (tip to the daemon's path, every state): mean {err.mean():.3f} mm, "
        f"RMS {math.sqrt(float((err ** 2).mean())):.3f} mm, max {err.max():.3f} mm "
        f"over {err.size} states\n"
        f"smallest clearance {clearance * 1e3:.3f} mm; {sent} deflections sent "
        f"({sent / max(drive_s, 1e-9):.0f} Hz); daemon commands accepted "
        f"{state.commands_accepted if state else '-'}, rejected "
        f"{state.commands_rejected if state else '-'}\n"
        f"safety {dict(safety)}; limiters {dict(limiters)}; holds {dict(holds)}; "
        f"{stalls} wait(s) of 0.5 s without a state\n"
        f"checks: FK of q_measured vs the state's tip {fk_gap_m * 1e6:.1f} µm at most; the "
        f"daemon's path vs the scene file's {path_offset_m * 1e3:.3f} mm at most"
        if err.size else "no state while moving"
    )
    return 0 if reached else 1


if __name__ == "__main__":
    sys.exit(main())
