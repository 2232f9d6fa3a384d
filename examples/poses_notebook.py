# %% [markdown]
# # The lab's poses in a notebook
# Cells (`# %%`) for Jupyter/VS Code, or run as a script:
# `python examples/poses_notebook.py --router tcp/127.0.0.1:7447 --out poses.png`.
# The localizer's pose frames become one NumPy array — rows (t, id, x, y, θ) — and a plot of
# the paths.

# %%
from __future__ import annotations

import argparse
import sys

import numpy as np

import mechalab

ROUTER, FLEET, SECONDS, OUT = None, None, 5.0, "poses.png"
if __name__ == "__main__" and "ipykernel" not in sys.modules:
    ap = argparse.ArgumentParser(description="the lab's poses into a NumPy array and a plot")
    ap.add_argument("--router", default=None)
    ap.add_argument("--fleet", default=None)
    ap.add_argument("--for", dest="seconds", type=float, default=SECONDS)
    ap.add_argument("--out", default=OUT)
    a = ap.parse_args()
    ROUTER, FLEET, SECONDS, OUT = a.router, a.fleet, a.seconds, a.out

# %%
with mechalab.connect(ROUTER, FLEET, sender="notebook") as lab:
    robots = lab.wait_for(timeout=30.0)
    rows = [(f.capture_time, p.id, p.x, p.y, p.theta)
            for f in lab.pose_frames(count=round(SECONDS * 25.0)) for p in f.poses]
poses = np.array(rows)  # columns: t [s lab], id, x [m], y [m], θ [rad]
print(f"{len(poses)} poses of robots {sorted(set(poses[:, 1].astype(int).tolist()))} over "
      f"{poses[-1, 0] - poses[0, 0]:.2f} s")

# %%
import matplotlib  # noqa: E402

if "ipykernel" not in sys.modules:
    matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

fig, ax = plt.subplots(figsize=(5, 5))
for rid in sorted(set(poses[:, 1].astype(int))):
    mine = poses[poses[:, 1] == rid]
    ax.plot(mine[:, 2], mine[:, 3], label=f"robot {rid}")
    ax.plot(mine[-1, 2], mine[-1, 3], "o", color=ax.lines[-1].get_color())
ax.set_xlabel("x [m]")
ax.set_ylabel("y [m]")
ax.set_aspect("equal")
ax.legend()
fig.savefig(OUT, dpi=80)
print(f"plot: {OUT}")
