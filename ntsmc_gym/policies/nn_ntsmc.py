"""NN-NTSMC: the NTSMC of Feng et al. (2002) whose switching part is replaced by an RBF
network that learns the lumped uncertainty online (Lewis, Yesildirek & Liu 1996 style weight
law), plus a small smooth robust term; the method of Mohammadi Asl, Shabbouei Hagh & Palm
(EAAI 2017).

Network inputs (``NNNTSMCConfig.inputs``, :data:`INPUT_FORMS`):

* ``"error"``: per joint ``[e_i, ė_i]`` on a 2-D tensor grid (the original form). In the
  ``full`` scenario the error stays well inside the grid's centre cell, so ``h(z) ≈ h(0)``
  and ``Ŵᵀh`` acts as a leaky integrator of ``s``.
* ``"reference"``: the desired trajectory ``[q_d, q̇_d, q̈_d]`` of *all* joints, i.e. the
  regressor of the desired-compensation adaptive law (Sadegh & Horowitz, *Int. J. Robotics
  Research* 9(3), 1990): along the reference, ``M0⁻¹ρ(q, q̇, q̈_d) ≈ M0⁻¹ρ(q_d, q̇_d, q̈_d)``.
  Noise-free inputs (the reference is known exactly).
* ``"state"``: the (estimated) ``[q, q̇]`` of all joints.
* ``"error+reference"``: the ``"error"`` grid of each joint next to the ``"reference"``
  basis.

The shared bases (``reference``, ``state``) are additive, a sum of separable 1-D RBF bases
(one 1-D Gaussian basis per input coordinate, plus a constant unit; a generalized additive
model, Hastie & Tibshirani 1990), so the size grows linearly, not exponentially, with the
input dimension: ``1 + D · z_centres`` per joint, ``D = 3n`` (reference) or ``2n`` (state).
Normalization (every coordinate to ``[−1, 1]`` over its range): positions by the task spec's
joint limits, ``(q − mid) / half_range``; velocities by ``dq_range`` and accelerations by
``ddq_range`` (config; the spec publishes no velocity limits).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._base import ControllerPolicy, per_joint
from .sliding import check_exponents

__all__ = ["INPUT_FORMS", "NNNTSMCConfig", "NNNTSMCPolicy"]

#: accepted values of ``NNNTSMCConfig.inputs``
INPUT_FORMS = ("error", "reference", "state", "error+reference")
#: most Gaussian centres per input (``n_centres``, ``z_centres``): the basis holds
#: ``n_centres²`` error features per joint, the memory and cost of every step
MAX_CENTRES = 100


@dataclass(frozen=True)
class NNNTSMCConfig:
    """Gains of the NN-NTSMC (units: s rad, u_s rad/s²).

    Surface: ``p``, ``q`` (odd, 1 < p/q < 2), ``beta``.
    Network inputs ``inputs`` (:data:`INPUT_FORMS`, module docstring). ``"error"`` grid (one
    net per joint, input ``z_i = [e_i, ė_i]``): ``n_centres`` per input on a grid spanning
    ``±e_range`` (rad) × ``±de_range`` (rad/s). Shared additive bases (``"reference"``,
    ``"state"``): ``z_centres`` 1-D Gaussians per normalized coordinate on ``[−1, 1]``,
    velocities normalized by ``dq_range`` (rad/s), accelerations by ``ddq_range`` (rad/s²),
    positions by the joint limits. Gaussian widths ``width`` × grid spacing;
    ``gain`` Γ (learning rate; with the default ``"reference"`` inputs and modulation
    1e6-5e6 works on the PUMA 560 under ``full``, docs/controllers.md), ``sigma``
    (σ-modification), ``w_max`` bound on ``‖Ŵ_i‖`` (projection, rad/s²), ``n_floor`` ν
    (rad/s) floor of ``|ė|`` inside ``N(ė)`` of the weight law (0 = the exact Lyapunov law).
    Robust part: ``k_s`` (1/s², linear in s), ``k_r`` (rad/s²) and ``phi`` (rad) of
    ``k_r tanh(s/φ)``; ``k_r_fraction`` ``c_r`` (``None``: off) raises it per joint to at
    least ``c_r τ_max,i / m_i`` (``m_i`` the diagonal of ``M0(q_home)``): the acceleration a
    torque uncertainty of ``c_r τ_max`` causes, i.e. a robust gain sized from the bound
    (module docstring of :class:`NNNTSMCPolicy`). Off by default: while reaching, ``K_s s``
    already exceeds the measured bound once ``|s|`` is above about 8 mrad (PUMA 560,
    ``full``), and raising ``k_r`` trades a few % RMSE for more chattering
    (docs/controllers.md).
    Modulation (Sanner & Slotine 1992): ``nn_band`` b (rad; ``None``: off) scales the
    network's output and its learning by ``m_i = exp(−s_i²/(2b²))``: the network acts near
    the surface, the robust terms alone during reaching (no weight wind-up while |s| ≫ b).
    Noise-aware learning rate: ``Γ_i = Γ / (1 + σ̂²_Δs,i / noise_ref²)`` with ``σ̂²_Δs,i`` an
    exponential average (time constant ``noise_tau`` s) of the squared step-to-step change of
    ``s_i``; ``noise_ref`` (rad) ``None`` disables it.
    Sampling: ``eq_limit`` κ caps the equivalent-control acceleration at ``κ |ė| / Δt`` (it
    cannot reverse ė within one control period); ``None`` = the continuous-time law.
    ``learn``: ``False`` disables the network (``Ŵ ≡ 0``, no weight update): the ablation
    ``nn-off`` = the same surface, equivalent control and robust term without learning.
    ``disturbance_feedforward`` (``"auto"``, ``True``, ``False``): add ``−tau_dist_hat`` to the
    torque; ``"auto"`` = when the observation has it (``ntsmc_gym.policies._base``).
    """

    p: int = 5
    q: int = 3
    beta: float | tuple[float, ...] = 25.0
    inputs: str = "reference"
    n_centres: int = 5
    e_range: float = 0.05
    de_range: float = 0.5
    z_centres: int = 5
    dq_range: float = 2.0
    ddq_range: float = 5.0
    width: float = 1.0
    gain: float = 3.0e6
    sigma: float = 1.0e-6
    w_max: float = 500.0
    n_floor: float = 0.1
    k_s: float | tuple[float, ...] = 2000.0
    k_r: float | tuple[float, ...] = 2.0
    k_r_fraction: float | None = None
    nn_band: float | None = 0.02
    phi: float | tuple[float, ...] = 0.02
    eq_limit: float | None = 0.5
    noise_ref: float | None = 5.0e-3
    noise_tau: float = 0.1
    learn: bool = True
    disturbance_feedforward: str | bool = "auto"


def _gaussians(z: np.ndarray, grid: np.ndarray, inv_2b2: float) -> np.ndarray:
    """1-D Gaussians ``exp(−(z − c_k)²/(2b²))``: (..., D) -> (..., D, m); exponents capped at
    80 (far-away inputs give ~1e-35, never slow subnormals)."""
    d = z[..., None] - grid
    d *= d
    d *= -inv_2b2  # exactly −(d²/(2b²)): IEEE negation is exact
    np.maximum(d, -80.0, out=d)
    return np.exp(d, out=d)


class NNNTSMCPolicy(ControllerPolicy):
    """Neural-network non-singular terminal sliding mode control.

    Control law (``e = q − q_d``, γ = p/q, B = diag β)::

        s    = e + B⁻¹ sig^γ(ė)
        τ    = M0(q)[q̈_d − a_eq − u_s] + C0(q, q̇) q̇ + G0(q)
        a_eq = clip((1/γ) B sig^{2−γ}(ė), ±κ|ė|/Δt)      (κ = eq_limit; None: no clip)
        u_s  = Ŵᵀ h(z) + K_s s + k_r tanh(s / φ)

    The clip is the sampled-data guard: ``(1/γ)B sig^{2−γ}`` has an infinite slope at ė = 0
    and, held over a control period, would reverse ė every step (a limit cycle of the
    torque); where the continuous law is realizable within one period it is unchanged.

    With M = M0 the closed loop is ``ṡ = N(ė)(M0⁻¹ρ − u_s)``, ``N = γ B⁻¹ diag|ė|^{γ−1}``;
    the network (per joint ``i``, Gaussian RBFs on the normalized input selected by
    ``inputs``, module docstring) approximates ``M0⁻¹ρ ≈ W*ᵀh``.

    Adaptation law (Lyapunov ``V = ½sᵀs + ½ tr(W̃ᵀΓ⁻¹W̃)``, which gives
    ``Ŵ̇_i = Γ h_i N_i s_i − σ Γ Ŵ_i``), discretized by explicit Euler at the control
    period and projected onto ``‖Ŵ_i‖ ≤ w_max``::

        Ŵ_i ← Π( Ŵ_i + Δt · Γ_i (h_i N̄_i(ė_i) s_i − σ Ŵ_i) ),
        N̄_i = γ β_i⁻¹ max(|ė_i|, ν)^{γ−1},
        Γ_i = Γ / (1 + σ̂²_Δs,i / noise_ref²)   (noise-aware rate, see the config)

    **The N(ė) factor is kept** (it is what cancels the cross term ``sᵀN W̃ᵀh`` in V̇;
    dropping it leaves ``sᵀ(I − N)W̃ᵀh``, of no sign), but floored at ``|ė| = ν``: exact N
    vanishes at ``ė = 0``, i.e. precisely when the arm tracks well, so learning would stall
    on the sliding surface. The floor adds a term bounded by ``γβ⁻¹ν^{γ−1}|s|‖W̃‖‖h‖`` to V̇,
    absorbed by the σ-modification and the robust term (uniform ultimate boundedness).
    ``Ŵ(0) = 0``; weights adapt during the episode and are reset at its start, per env.

    Smoothness: no ``sign``; the NN carries the compensation, ``K_s s`` and the small
    ``k_r tanh(s/φ)`` keep the reaching phase robust. ``sliding_variable``: last ``s``;
    :attr:`weights` the current ``Ŵ`` (n_envs, n, n_basis).
    """

    config_class = NNNTSMCConfig
    name = "nn-ntsmc"

    def _setup(self) -> None:
        c, n = self.config, self.n
        self.gamma = check_exponents(c.p, c.q)
        self.beta = per_joint("beta", c.beta, n)
        self.k_s = per_joint("k_s", c.k_s, n, allow_zero=True)
        self.k_r = per_joint("k_r", c.k_r, n, allow_zero=True)
        self.phi = per_joint("phi", c.phi, n)
        if c.k_r_fraction is not None:
            if not (np.isfinite(c.k_r_fraction) and c.k_r_fraction > 0):
                raise ValueError(f"k_r_fraction must be None or > 0, got {c.k_r_fraction!r}")
            m = np.diag(self.model.mass_matrix(self.specs.home))
            self.k_r = np.maximum(self.k_r, c.k_r_fraction * self.torque_limits / m)
        if not isinstance(c.learn, bool | np.bool_):
            raise ValueError(f"learn must be True or False, got {c.learn!r}")
        if not isinstance(c.inputs, str) or c.inputs not in INPUT_FORMS:
            raise ValueError(f"inputs must be one of {INPUT_FORMS}, got {c.inputs!r}")
        for name in ("n_centres", "z_centres"):
            v = getattr(c, name)
            if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < 2:
                raise ValueError(f"{name} must be an integer >= 2, got {v!r}")
            if v > MAX_CENTRES:  # n_centres² basis functions per joint and env
                raise ValueError(f"{name} must be at most {MAX_CENTRES}, got {v!r}")
        if c.noise_ref is not None and not (np.isfinite(c.noise_ref) and c.noise_ref > 0):
            raise ValueError(f"noise_ref must be None or > 0, got {c.noise_ref!r}")
        for name in ("e_range", "de_range", "dq_range", "ddq_range", "width", "gain", "w_max",
                     "noise_tau"):
            v = getattr(c, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive finite number, got {v!r}")
        if c.nn_band is not None and not (np.isfinite(c.nn_band) and c.nn_band > 0):
            raise ValueError(f"nn_band must be None or > 0, got {c.nn_band!r}")
        if c.eq_limit is not None and not (np.isfinite(c.eq_limit) and 0 < c.eq_limit <= 1):
            raise ValueError(f"eq_limit must be None or in (0, 1], got {c.eq_limit!r}")
        for name in ("sigma", "n_floor"):
            v = getattr(c, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
        # "error" grid: separable Gaussians on [e/e_range, ė/de_range]
        self._use_err = c.inputs in ("error", "error+reference")
        grid = np.linspace(-1.0, 1.0, int(c.n_centres))
        self._grid = grid
        ce, cd = np.meshgrid(grid, grid, indexing="ij")
        self.centres = np.stack([ce.ravel(), cd.ravel()], axis=1)  # (m², 2), normalized
        b = c.width * (grid[1] - grid[0])
        self._inv_2b2 = 1.0 / (2.0 * b * b)
        self._scale = np.array([c.e_range, c.de_range])
        self._scale2 = np.repeat(self._scale, n)  # (2n,): e_range for e, de_range for ė
        n_err = self.centres.shape[0] if self._use_err else 0
        # shared additive basis: 1-D Gaussians per normalized coordinate + a constant unit
        self._shared = {"error": None, "state": "state"}.get(c.inputs, "reference")
        n_sh = 0
        if self._shared is not None:
            lim = np.asarray(self.specs.joint_limits, dtype=float)
            mid, half = lim.mean(axis=1), 0.5 * (lim[:, 1] - lim[:, 0])
            zero, one = np.zeros(n), np.ones(n)
            if self._shared == "reference":
                off = (mid, zero, zero)
                scl = (half, one * c.dq_range, one * c.ddq_range)
            else:
                off, scl = (mid, zero), (half, one * c.dq_range)
            self._z_off = np.concatenate(off)
            self._z_inv = 1.0 / np.concatenate(scl)
            self._z_grid = np.linspace(-1.0, 1.0, int(c.z_centres))
            bz = c.width * (self._z_grid[1] - self._z_grid[0])
            self._z_inv_2b2 = 1.0 / (2.0 * bz * bz)
            n_sh = 1 + self._z_off.size * int(c.z_centres)
        self.n_shared = n_sh
        self.n_basis = n_err + n_sh
        self._W = np.zeros((0, n, self.n_basis))
        self._s_prev = np.zeros((0, n))
        self._ds2 = np.zeros((0, n))
        self._fresh = np.zeros(0, dtype=bool)
        self._any_fresh = False
        self._ema = min(1.0, self.dt / c.noise_tau)
        self._inv_beta = 1.0 / self.beta
        self._inv_phi = 1.0 / self.phi
        self._beta_over_gamma = self.beta / self.gamma
        self._gamma_over_beta = self.gamma / self.beta
        self._eq_slope = None if c.eq_limit is None else c.eq_limit / self.dt
        self._nu_pow = float(c.n_floor) ** (self.gamma - 1.0)
        self._mod_k = None if c.nn_band is None else -0.5 / float(c.nn_band) ** 2
        # Γ is stated for the "error" grid: the applied rate is Γ·‖h_err(0)‖²/‖h(0)‖² (h(0): the
        # basis at the centre of every normalized input), so that the adaptive loop's gain
        # Γ‖h‖² is about the same for every input form (factor 1 for "error")
        h0 = np.exp(-self._inv_2b2 * grid**2)
        e0 = float(np.sum(h0**2)) ** 2  # ‖h_err(0)‖² (separable grid)
        total0 = e0 if self._use_err else 0.0
        if self._shared is not None:
            total0 += 1.0 + self._z_off.size * float(
                np.sum(np.exp(-2.0 * self._z_inv_2b2 * self._z_grid**2)))
        self.rate_scale = e0 / total0
        self._rate0 = self.dt * c.gain * self.rate_scale
        self._noise2 = 0.0 if c.noise_ref is None else float(c.noise_ref) ** 2
        self._rate0_noise2 = self._rate0 * self._noise2
        self._w_max2 = float(c.w_max) ** 2

    # ------------------------------------------------------------------ memory
    def _allocate(self, n_envs: int) -> None:
        self._W = np.zeros((n_envs, self.n, self.n_basis))
        self._s_prev = np.zeros((n_envs, self.n))
        self._ds2 = np.zeros((n_envs, self.n))
        self._fresh = np.ones(n_envs, dtype=bool)
        self._any_fresh = True
        if self._shared is not None:  # feature buffer: [1-D Gaussians (D·m), constant 1]
            self._hbuf = np.ones((n_envs, self.n_shared))
            d = self._z_off.size
            self._gview = self._hbuf[:, :-1].reshape(n_envs, d, self._z_grid.size)
            if not np.shares_memory(self._gview, self._hbuf):  # pragma: no cover
                raise RuntimeError("feature buffer view failed")

    def _reset_envs(self, mask: np.ndarray) -> None:
        self._W[mask] = 0.0
        self._ds2[mask] = 0.0
        self._fresh[mask] = True
        self._any_fresh = True

    @property
    def weights(self) -> np.ndarray:
        """Current network weights Ŵ, (n_envs, n, n_basis), rad/s²."""
        return self._W.copy()

    def basis(self, e: np.ndarray, de: np.ndarray) -> np.ndarray:
        """The ``"error"`` grid's RBF activations, (B, n) inputs -> (B, n, n_centres²)."""
        # separable Gaussians: h_(jk) = g(e / e_range - c_j) g(ė / de_range - c_k), both
        # inputs in one array (B, 2n, n_centres)
        n = e.shape[-1]
        z = np.concatenate((e, de), axis=-1)
        z /= self._scale2
        g = _gaussians(z, self._grid, self._inv_2b2)
        m = self._grid.size
        return (g[..., :n, :, None] * g[..., n:, None, :]).reshape(*e.shape, m * m)

    def shared_basis(self, x: np.ndarray) -> np.ndarray:
        """The shared additive basis for raw inputs ``x`` (B, D) (``[q_d, q̇_d, q̈_d]`` or
        ``[q, q̇]`` concatenated) -> (B, 1 + D·z_centres): 1-D Gaussians, then the constant."""
        if self._shared is None:
            raise ValueError(f"inputs={self.config.inputs!r} has no shared basis")
        g = _gaussians((x - self._z_off) * self._z_inv, self._z_grid, self._z_inv_2b2)
        return np.concatenate((g.reshape(x.shape[0], -1), np.ones((x.shape[0], 1))), axis=1)

    def _shared_features(self, q, dq, q_d, dq_d, ddq_d) -> np.ndarray:
        """Shared features into the preallocated buffer, (B, n_shared)."""
        x = (np.concatenate((q_d, dq_d, ddq_d), axis=1) if self._shared == "reference"
             else np.concatenate((q, dq), axis=1))
        x -= self._z_off
        x *= self._z_inv
        d = np.subtract(x[:, :, None], self._z_grid, out=self._gview)
        d *= d
        d *= -self._z_inv_2b2
        np.maximum(d, -80.0, out=d)
        np.exp(d, out=d)
        return self._hbuf

    # ------------------------------------------------------------------ law
    def _control(self, q, dq, q_d, dq_d, ddq_d):
        c = self.config
        e = q - q_d
        de = dq - dq_d
        a = np.abs(de)
        sgn = np.sign(de)
        pw = a ** (self.gamma - 1.0)
        s = a * pw  # |ė|^γ
        s *= sgn
        s *= self._inv_beta
        s += e  # ntsmc_surface
        self._sliding = s
        u_s = self.k_s * s
        mod = None
        if c.learn:
            if self._use_err:
                h = self.basis(e, de)
                if self._shared is not None:
                    hs = self._shared_features(q, dq, q_d, dq_d, ddq_d)
                    h = np.concatenate(
                        (h, np.broadcast_to(hs[:, None, :], (*s.shape, self.n_shared))), axis=2)
                u_nn = np.matmul(self._W[:, :, None, :], h[:, :, :, None])[:, :, 0, 0]
            else:
                h = self._shared_features(q, dq, q_d, dq_d, ddq_d)
                u_nn = np.matmul(self._W, h[:, :, None])[:, :, 0]
            if c.nn_band is not None:  # Sanner-Slotine modulation m = exp(−s²/(2b²))
                mod = s * s
                mod *= self._mod_k
                np.exp(mod, out=mod)
                u_nn *= mod
            u_s += u_nn
        r = s * self._inv_phi
        np.tanh(r, out=r)
        r *= self.k_r
        u_s += r
        # equivalent control (q/p) β sig^{2-γ}(ė), capped at κ|ė|/Δt (both have ė's sign)
        a_eq = a ** (2.0 - self.gamma)
        a_eq *= self._beta_over_gamma
        if self._eq_slope is not None:
            np.minimum(a_eq, self._eq_slope * a, out=a_eq)
        a_eq *= sgn
        v = ddq_d - a_eq
        v -= u_s
        tau = self.model.inverse_dynamics(q, dq, v)  # M0 v + C0 q̇ + G0 (RNEA)
        if c.learn:
            self._learn(s, pw, h, mod)
        return tau

    def _learn(self, s: np.ndarray, pw: np.ndarray, h: np.ndarray,
               mod: np.ndarray | None) -> None:
        """Weight law: explicit Euler over one control period, then the norm projection;
        ``pw = |ė|^{γ−1}``, ``mod`` the modulation m (B, n) or ``None``."""
        c = self.config
        # N̄ = γβ⁻¹ max(|ė|, ν)^{γ−1} = γβ⁻¹ max(|ė|^{γ−1}, ν^{γ−1}) (monotone power)
        n_bar = np.maximum(pw, self._nu_pow)
        n_bar *= self._gamma_over_beta
        if mod is not None:
            n_bar *= mod
        if c.noise_ref is not None:
            ds = s - self._s_prev
            if self._any_fresh:  # first step of an episode: no Δs yet
                ds[self._fresh] = 0.0
                upd = ds * ds
                upd -= self._ds2
                upd *= self._ema
                upd[self._fresh] = 0.0
            else:
                upd = ds * ds
                upd -= self._ds2
                upd *= self._ema
            self._ds2 += upd
            rate = self._ds2 + self._noise2  # Γ_i Δt = Γ Δt s_ref² / (s_ref² + σ̂²)
            np.divide(self._rate0_noise2, rate, out=rate)
        else:
            rate = np.full_like(s, self._rate0)
        self._s_prev = s
        if self._any_fresh:
            self._fresh[:] = False
            self._any_fresh = False
        W = self._W
        if c.sigma > 0.0:  # Ŵ ← (1 − Δt Γ_i σ) Ŵ + Δt Γ_i N̄_i s_i h_i
            decay = rate * -c.sigma
            decay += 1.0
            W *= decay[:, :, None]
        n_bar *= s
        n_bar *= rate
        if h.ndim == 3:
            h *= n_bar[:, :, None]  # h is this step's own array
            W += h
        else:
            W += n_bar[:, :, None] * h[:, None, :]
        flat = W.reshape(-1)
        if flat.dot(flat) > self._w_max2:  # some row may exceed w_max: project row-wise
            nrm2 = np.einsum("bjm,bjm->bj", W, W)
            if nrm2.max() > self._w_max2:
                W *= np.minimum(1.0, c.w_max / np.sqrt(np.maximum(nrm2, 1e-300)))[:, :, None]
