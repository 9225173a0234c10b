"""Image-based visual servoing (formulary §17, corrections §17) of a free-flying camera.

IBVS is a kinematic law (its output is the camera twist v_c = −k L̂⁺(s − s*), no torque),
so it has no scenario file; this script is its example. With L̂ at the current features and
the true depths, ṡ = −k LL⁺(s − s*): the feature error decays as e^{−kt} (up to its part
outside the range of the 8×6 interaction matrix L):

    python examples/visual_servoing.py
"""

import numpy as np

from roboctrl.vision import IBVS, PinholeCamera, look_at, points_in_camera, simulate_camera

camera = PinholeCamera(800.0)
a = 0.1
target = np.array([[a, a, 0.0], [-a, a, 0.0], [-a, -a, 0.0], [a, -a, 0.0]])  # world frame
T_goal = look_at([0.0, 0.0, 0.6], [0.0, 0.0, 0.0], up=[0.0, 1.0, 0.0])
s_d = camera.project(points_in_camera(T_goal, target)).reshape(-1)
law = IBVS(camera, s_d, k=1.5, interaction="current", depth="true")

T0 = look_at([0.08, -0.05, 0.75], [0.02, 0.01, 0.0], up=[0.3, 1.0, 0.0])  # shifted, rolled
res = simulate_camera(law, target, T0, T=3.0, dt=0.01)

e = res.error_norm()
print(f"feature error {e[0]:.1f} → {e[-1]:.2e} (image units) in {res.t[-1]:.1f} s")
print(f"e(1 s)/e(0) = {e[100] / e[0]:.4f}, e^(-k·1 s) = {np.exp(-1.5):.4f}")
print("final camera position", np.round(res.position[-1], 4), "goal", T_goal[:3, 3])
