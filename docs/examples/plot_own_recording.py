"""
Your own recording: formats, residual, K and kP
===============================================

A recording goes through a file (here a CSV written from the synthetic
reach), is smoothed, and a small grid of the mixture's size :math:`K` and
the spring's stiffness :math:`k_P` is judged by the reproduction's 3-D error.
"""

# %%
# Write and read a recording
# --------------------------
# CSV: a header ``t,x,y,z`` and one row per point, frames in time order,
# points base to tip, in seconds and metres.
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import octoskill as o

folder = Path(tempfile.mkdtemp())
o.save_demonstration(o.synthetic_reach(seed=1), folder / "reach.csv")
print((folder / "reach.csv").read_text().splitlines()[:3])
demo = o.load_demonstration(folder / "reach.csv")

# %%
# The residual
# ------------
# How far the tracked points lie from the smoothed surface; near the
# tracker's noise, the surface explains the motion.
arm = o.smooth(demo)
chain = o.decompose(arm)
print(f"residual: RMS {arm.residual_rms_pct:.2f} %, max {arm.residual_max_pct:.2f} %")


# %%
# K and kP by reproduction error
# ------------------------------
# Grids of cells over (s, t) (the default layout), about K cells each.
def rms(model):
    e = np.linalg.norm(model.reproduce().positions() - chain.positions(), axis=-1)
    return 100 * np.sqrt((e**2).mean()) / chain.arm_length


ks, kps = [24, 96, 448], [100.0, 300.0, 600.0]
table = np.array([[rms(o.DSGMR(k, kp=kp).fit(chain)) for kp in kps] for k in ks])
fig, ax = plt.subplots(figsize=(5, 3.5))
image = ax.imshow(table, cmap="viridis_r")
ax.set(xticks=range(len(kps)), xticklabels=[f"{kp:g}" for kp in kps], xlabel="kP",
       yticks=range(len(ks)), yticklabels=ks, ylabel="K", title="imitation RMS error (% of arm length)")
for (i, j), v in np.ndenumerate(table):
    ax.text(j, i, f"{v:.2f}", ha="center", va="center", color="w" if v > table.mean() else "k")
fig.colorbar(image)
fig.tight_layout()
