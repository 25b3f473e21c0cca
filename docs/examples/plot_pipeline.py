"""
The pipeline, step by step
==========================

From a recorded reach to a robot that imitates it: every step of
``octoskill demo`` with the figure it draws. The numbers printed here are
from this very run.
"""

# %%
# 1. The demonstration
# --------------------
# The embedded synthetic reach: a bend travelling from base to tip with a
# bell-shaped speed profile and proximal elongation, tracked with 1 mm noise
# at 95-105 points per frame.
import numpy as np
import octoskill as o
from octoskill import plots

demo = o.synthetic_reach(seed=0)
print(f"{demo.n_frames} frames over {demo.duration:.2f} s, "
      f"{min(demo.n_points)}-{max(demo.n_points)} points per frame")

# %%
# 2. Smoothing
# ------------
# A smooth surface :math:`\mathbf{p}(s, t)` per coordinate, fitted by least
# squares with the base held fixed, evaluated on a 50 x 50 grid of arm index
# :math:`s` and time :math:`t`.
arm = o.smooth(demo)
print(f"residual: RMS {arm.residual_rms_pct:.2f} %, max {arm.residual_max_pct:.2f} % "
      f"of the arm length ({1e3 * arm.arm_length:.0f} mm)")
plots.plot_smoothing(demo, arm)

# %%
# 3. Link chain
# -------------
# Each link's rotation relative to the previous link (ZYX Euler angles) and
# its length: :math:`\mathbf{x}(s, t) = [\theta_z, \theta_y, \theta_x, \Delta L]`.
# Forward kinematics gives the points back to round-off.
chain = o.decompose(arm)
print("round trip:", float(np.abs(chain.positions() - arm.positions).max()), "m")
plots.plot_arm_poses(chain)

# %%
# 4-6. Attractor, mixture, reproduction
# -------------------------------------
# The surfaces follow :math:`\ddot{\mathbf{x}} = k_P(\mathbf{y} - \mathbf{x}) - k_V\dot{\mathbf{x}}`;
# a Gaussian mixture over :math:`[s, t, \mathbf{y}]` learns the attractor
# :math:`\mathbf{y}`, Gaussian mixture regression queries it and the
# integration reproduces the motion.
model = o.DSGMR(random_state=0).fit(chain)
reproduction = model.reproduce()
e = np.linalg.norm(reproduction.positions() - chain.positions(), axis=-1)
print(f"imitation: RMS {100 * np.sqrt((e**2).mean()) / chain.arm_length:.2f} %, "
      f"max {100 * e.max() / chain.arm_length:.2f} % (K = {model.n_components_})")
plots.plot_surfaces({"demonstration": chain, "reproduction": reproduction})

# %%
# 7. Transfer to the robot
# ------------------------
# Two constant-curvature modules; each module's bending direction, angle and
# length over time, and the robot's surfaces, piecewise constant per module.
tr = o.transfer(chain)
print(f"transferred policy: tip error {tr.initial_tip_error_pct:.2f} % of the arm length")
plots.plot_robot_surfaces(tr)

# %%
# 8. Refinement
# -------------
# Reward-weighted regression on the robot's tip error at t = 0.2, 0.5 and 1.
best = o.refine(tr.problem, "rwr", n_iter=40, random_state=0)
print(f"after 40 iterations: {best.error_pct[-1]:.3f} %")
plots.plot_tips(tr, best.policy)
