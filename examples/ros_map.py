"""A ROS map_server map in a risk request, without ROS.

It loads ``maps/room.yaml`` (a map_server YAML + PGM; ``maps/make_map.py`` draws it)
with :func:`occrisk.ros.load_map`, takes the robot's start belief from an AMCL-style
``geometry_msgs/PoseWithCovarianceStamped`` (here a stand-in built from
``SimpleNamespace``; a rospy or rclpy message works the same) with
:func:`occrisk.ros.belief_from_pose_with_covariance`, and asks for the collision risk
of driving through the room's doorway past its pillar, in this process
(:class:`occrisk.LocalRiskClient`, no server needed):

    .venv/bin/python examples/ros_map.py [--samples 2000]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from occrisk import LocalRiskClient, OccriskError, ros

HERE = Path(__file__).resolve().parent
MAP = HERE / "maps" / "room.yaml"
THRESHOLD = 0.01
SPEED, DT, STEPS = 0.5, 0.2, 36  # m/s, s: 3.6 m straight ahead, through the doorway


def amcl_pose() -> SimpleNamespace:
    """A PoseWithCovarianceStamped at (0, 1.5) m heading along +x: 3 cm and 2 degrees
    standard deviations, as AMCL would publish on /amcl_pose."""
    covariance = np.zeros((6, 6))
    covariance[[0, 1, 5], [0, 1, 5]] = [0.03**2, 0.03**2, np.radians(2.0) ** 2]
    pose = SimpleNamespace(
        position=SimpleNamespace(x=0.0, y=1.5, z=0.0),
        orientation=SimpleNamespace(x=0.0, y=0.0, z=0.0, w=1.0),
    )
    return SimpleNamespace(
        header=SimpleNamespace(frame_id="map"),
        pose=SimpleNamespace(pose=pose, covariance=covariance.ravel().tolist()),
    )


def request(samples: int) -> dict:
    """The /v1/risk body: a 20 cm disc robot (unicycle) driving straight at SPEED."""
    grid = ros.load_map(MAP, id="room", unknown_probability=0.5)
    belief = ros.belief_from_pose_with_covariance(amcl_pose())
    return {
        "robot": {
            "motion": {"model": "unicycle", "dt": DT},
            "belief": belief.model_dump(),
            "process_noise": np.diag([5e-5, 5e-5, 5e-5]).tolist(),  # per step
            "shape": {"type": "circle", "radius": 0.2},
        },
        "controls": [[SPEED, 0.0]] * STEPS,
        "grids": [grid.model_dump()],
        "monte_carlo": {"samples": samples, "seed": 7},
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=2000, help="Monte Carlo samples")
    args = parser.parse_args(argv)
    body = request(args.samples)
    grid = body["grids"][0]
    cells = np.asarray(grid["occupancy"])
    print(
        f"map {MAP.name}: {grid['width']} x {grid['height']} cells of {grid['resolution']} m, "
        f"origin {grid['origin']}, {np.sum(cells == 100)} occupied, {np.sum(cells == -1)} unknown"
    )
    try:
        with LocalRiskClient() as client:
            result = client.risk(body)
    except OccriskError as exc:
        print(f"ros_map: {exc}", file=sys.stderr)
        return 2
    p = result.grid("room").p_collision
    assert p.monte_carlo is not None
    print(f"{'t s':>5} {'x m':>6} {'y m':>6} {'P analytic':>11} {'P MC':>8}")
    for k in range(0, STEPS + 1, 4):
        x, y = result.belief.mean[k, :2]
        analytic, mc = p.analytic[k], p.monte_carlo[k]
        print(f"{result.times[k]:>5.1f} {x:>6.2f} {y:>6.2f} {analytic:>11.2e} {mc:>8.4f}")
    k = int(np.argmax(p.monte_carlo))
    print(
        f"peak at {result.times[k]:.1f} s: {p.analytic[k]:.2e} analytic, {p.monte_carlo[k]:.4f} MC"
    )
    trajectory = result.trajectory.p_collision
    bound, source = trajectory.decision_bound()
    print(
        f"\nP(collision on the way) = {trajectory.monte_carlo:.4f} (Monte Carlo, "
        f"{args.samples} samples); {source} {bound:.4f}: "
        f"{'safe' if bound < THRESHOLD else 'not safe'} at {THRESHOLD:.0%}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
