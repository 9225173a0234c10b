"""A control law that is not built in, on both simulation paths (docs/extending.md).

PD with a saturated proportional action and gravity compensation: per joint

    u_i = k_Pi ε_i tanh((q_di − q_i)/ε_i) − k_Di q̇_i + ĝ_i(q)

Near the set-point (|e_i| ≪ ε_i) it is the PD with gravity compensation of formulary §8;
far from it the proportional torque saturates at k_Pi ε_i, so a large initial error does
not ask for a large torque. With ĝ = g it is globally asymptotically stable: along the
closed loop V = ½ q̇ᵀM(q)q̇ + Σ_i k_Pi ε_i² ln cosh(e_i/ε_i) has V̇ = −q̇ᵀ(K_D + F_v)q̇ ≤ 0,
and LaSalle gives q → q_d (Kelly, Santibáñez & Loría, "Control of Robot Manipulators in
Joint Space", Springer 2005, bounded PD-type regulators).

Run it: ``python examples/custom_law.py`` simulates it on the 2R on both backends.
"""

import math

import numpy as np

from roboctrl.control import Controller
from roboctrl.kernel import LawKernel, NoKernel, Params, jit, kernel_key, memo


def _per_joint(name, x, n):
    """A positive gain per joint, with optional leading batch axes: shape (..., n)."""
    a = np.asarray(x, dtype=float)
    a = np.full(n, float(a)) if a.ndim == 0 else a
    if a.shape[-1] != n or not np.all(a > 0):
        raise ValueError(f"{name}: expected positive values of shape (..., {n}), got {x!r}")
    return a


class SaturatedPD(Controller):
    """:math:`u = K_P\\,\\varepsilon \\tanh((q_d - q)/\\varepsilon) - K_D\\dot q + \\hat g(q)`
    (elementwise; see the module notes).

    ``model`` is the law's nominal model (its ``gravity``); ``Kp``, ``Kd``, ``eps`` are
    per-joint values (a scalar for every joint; leading axes are a batch of gain sets).
    """

    EQUATION = r"u = K_P\varepsilon\tanh((q_d - q)/\varepsilon) - K_D\dot q + \hat g(q)"

    def __init__(self, model, Kp, Kd, eps, q_d):
        from roboctrl.trajectory import Constant

        self.model, self.n = model, int(model.n)
        self.Kp = _per_joint("Kp", Kp, self.n)
        self.Kd = _per_joint("Kd", Kd, self.n)
        self.eps = _per_joint("eps", eps, self.n)
        self.reference = Constant(q_d)  # the set-point (and the errors of the result)
        self.q_d = self.reference.q_d
        self._freeze()

    @property
    def batch_shape(self):
        return np.broadcast_shapes(self.Kp.shape[:-1], self.Kd.shape[:-1], self.eps.shape[:-1])

    # -- the numpy method: the readable reference ----------------------------------------
    def torque(self, t, q, dq, z):
        q, dq = np.asarray(q, float), np.asarray(dq, float)
        e = self.q_d - q
        return self.Kp * self.eps * np.tanh(e / self.eps) - self.Kd * dq + self.model.gravity(q)

    def state_derivative(self, t, q, dq, z):
        return np.zeros(np.broadcast_shapes(np.shape(q)[:-1], self.batch_shape) + (0,))

    # -- the compiled form -----------------------------------------------------------------
    def kernel(self, n):
        """The :class:`~roboctrl.kernel.LawKernel`: parameter row ``Kp``, ``Kd``, ``eps``,
        ``q_d`` (n each), then the nominal model's vector ``model.p``."""
        if n != self.n:
            raise NoKernel(f"the law SaturatedPD is for {self.n} joints, the robot has {n}")
        make = getattr(self.model, "kernel", None)
        if make is None:
            raise NoKernel(f"the nominal model {type(self.model).__name__} of SaturatedPD "
                           f"has no compiled kernel")
        mk = make()  # may raise NoKernel itself, with its reason
        params = Params.of(Kp=(self.Kp, (n,)), Kd=(self.Kd, (n,)), eps=(self.eps, (n,)),
                           q_d=(self.q_d, (n,)), **{"model.p": (mk.p, mk.p.shape)})
        key = kernel_key(saturated_pd_kernel, n, mk)
        return LawKernel(fn=memo(key, lambda: saturated_pd_kernel(n, mk)), key=key,
                         params=params, work=n, nominal=mk)


def saturated_pd_kernel(n, mk):
    """Compile the law for ``n`` joints over the gravity kernel of the nominal model ``mk``
    (``n`` and the offsets into ``P`` are constants of the compiled code)."""
    gravity = mk.gravity
    KD, EPS, QD, PM = n, 2 * n, 3 * n, 4 * n  # where Kd, eps, q_d, model.p start in P
    PE = PM + mk.p.shape[0]

    def saturated_pd(t, q, dq, z, P, u, dz, w):
        gravity(q, P[PM:PE], w)  # ĝ(q) into the scratch w[0:n]
        for i in range(n):
            eps = P[EPS + i]
            u[i] = P[i] * eps * math.tanh((P[QD + i] - q[i]) / eps) - P[KD + i] * dq[i] + w[i]

    return jit(saturated_pd, cache=False)


if __name__ == "__main__":
    import roboctrl
    from roboctrl.models import Planar2R

    robot = Planar2R(fv=(0.3, 0.2))
    law = SaturatedPD(robot, Kp=[200.0, 100.0], Kd=[30.0, 15.0], eps=0.25, q_d=[0.8, -0.4])
    fast = roboctrl.simulate(robot, law, 2.0, q0=[0.0, 0.0], dt=2e-3)  # backend="auto"
    slow = roboctrl.simulate(robot, law, 2.0, q0=[0.0, 0.0], dt=2e-3, backend="numpy")
    print(f"backend: {fast.backend}; the other run: {slow.backend} ({slow.backend_reason})")
    print(f"largest difference of q between the two: {np.abs(fast.q - slow.q).max():.1e} rad")
    print(f"final error {float(fast.final_error()):.1e} rad, peak torque "
          f"{float(fast.peak_torque().max()):.1f} N m (proportional part ≤ k_P ε = 50 N m)")
