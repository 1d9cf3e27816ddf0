#!/usr/bin/env python3
"""Generate independent UR10 kinematics reference vectors with the Robotics Toolbox for Python.

Run once (pip install roboticstoolbox-python==1.5.0); the output CSVs are committed and read by
tests/it/kin_reference.rs. Nothing in the build runs this script.

  python3 tests/data/gen_rtb_vectors.py

Models:
  ur10       roboticstoolbox.models.DH.UR10() as shipped (manufacturer nominal, d4 = 163.941 mm,
             no joint offsets): the UR controller's joint convention.
  ur10-paper the paper's Table I (d4 = 163.9 mm) with theta_DH = q + (0, -90, 0, -90, 0, 0) deg,
             built as an rtb.DHRobot from RevoluteDH links with `offset`.
  ur10-factory the UR10 nominal table plus the [mounting] deltas of tests/data/ur10_calibration.conf
             (delta_theta as the links' `offset`), read here with Python's own list parsing: the
             check of `jointwatch kin import-ur-calibration`.
Columns: q1_deg..q6_deg (the model's joint convention), T00..T23 (base-to-flange transform,
row-major, translation in mm), J00..J55 (geometric Jacobian in the base frame, jacob0, row-major,
rows vx vy vz wx wy wz; linear rows in mm/rad, angular in rad/rad).
"""
import numpy as np
import roboticstoolbox as rtb
from math import pi


def paper_model():
    d = [0.1273, 0, 0, 0.1639, 0.1157, 0.0922]
    a = [0, -0.612, -0.5723, 0, 0, 0]
    alpha = [pi / 2, 0, 0, pi / 2, -pi / 2, 0]
    offset = [0, -pi / 2, 0, -pi / 2, 0, 0]
    links = [rtb.RevoluteDH(d=d[i], a=a[i], alpha=alpha[i], offset=offset[i]) for i in range(6)]
    return rtb.DHRobot(links, name="ur10-paper")


def factory_model(conf_path):
    deltas = {}
    section = None
    for line in open(conf_path):
        line = line.split("#")[0].strip()
        if line.startswith("["):
            section = line.strip("[]")
        elif section == "mounting" and "=" in line:
            k, v = (x.strip() for x in line.split("=", 1))
            if v.startswith("["):
                deltas[k] = [float(x) for x in v.strip("[]").split(",")]
    d = [0.1273, 0, 0, 0.163941, 0.1157, 0.0922]
    a = [0, -0.612, -0.5723, 0, 0, 0]
    alpha = [pi / 2, 0, 0, pi / 2, -pi / 2, 0]
    links = [
        rtb.RevoluteDH(
            d=d[i] + deltas["delta_d"][i],
            a=a[i] + deltas["delta_a"][i],
            alpha=alpha[i] + deltas["delta_alpha"][i],
            offset=deltas["delta_theta"][i],
        )
        for i in range(6)
    ]
    return rtb.DHRobot(links, name="ur10-factory")


def write(robot, path, seed, n):
    rng = np.random.default_rng(seed)
    cols = [f"q{i}_deg" for i in range(1, 7)]
    cols += [f"T{r}{c}" for r in range(3) for c in range(4)]
    cols += [f"J{r}{c}" for r in range(6) for c in range(6)]
    with open(path, "w") as f:
        f.write(f"# roboticstoolbox-python {rtb.__version__}, model {robot.name}, numpy seed {seed}\n")
        f.write(",".join(cols) + "\n")
        for _ in range(n):
            q = rng.uniform(-pi, pi, 6)
            T = robot.fkine(q).A
            J = robot.jacob0(q)
            vals = list(np.degrees(q))
            for r in range(3):
                for c in range(4):
                    vals.append(T[r, c] * (1000.0 if c == 3 else 1.0))
            for r in range(6):
                for c in range(6):
                    vals.append(J[r, c] * (1000.0 if r < 3 else 1.0))
            f.write(",".join(f"{v:.12g}" for v in vals) + "\n")


if __name__ == "__main__":
    import os
    here = os.path.dirname(os.path.abspath(__file__))
    write(rtb.models.DH.UR10(), os.path.join(here, "rtb_ur10.csv"), 20261213, 200)
    write(paper_model(), os.path.join(here, "rtb_ur10_paper.csv"), 20261214, 200)
    write(
        factory_model(os.path.join(here, "ur10_calibration.conf")),
        os.path.join(here, "rtb_ur10_factory.csv"),
        20261215,
        200,
    )
