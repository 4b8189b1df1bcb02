"""NN-NTSMC: the NTSMC of Feng et al. (2002) whose switching part is replaced by an RBF
network that learns the lumped uncertainty online (Lewis, Yesildirek & Liu 1996 style weight
law), plus a small smooth robust term; the method of Mohammadi Asl, Shabbouei Hagh & Palm
(EAAI 2017)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._base import ControllerPolicy, per_joint
from .sliding import check_exponents

__all__ = ["NNNTSMCConfig", "NNNTSMCPolicy"]


@dataclass(frozen=True)
class NNNTSMCConfig:
    """Gains of the NN-NTSMC (units: s rad, u_s rad/s²).

    Surface: ``p``, ``q`` (odd, 1 < p/q < 2), ``beta``.
    Network (one per joint, input ``z_i = [e_i, ė_i]``): ``n_centres`` per input on a grid
    spanning ``±e_range`` (rad) × ``±de_range`` (rad/s), Gaussian widths ``width`` × grid
    spacing; ``gain`` Γ (learning rate), ``sigma`` (σ-modification), ``w_max`` bound on
    ``‖Ŵ_i‖`` (projection, rad/s²), ``n_floor`` ν (rad/s) floor of ``|ė|`` inside ``N(ė)``
    of the weight law (0 = the exact Lyapunov law).
    Robust part: ``k_s`` (1/s², linear in s), ``k_r`` (rad/s²) and ``phi`` (rad) of
    ``k_r tanh(s/φ)``.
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
    n_centres: int = 5
    e_range: float = 0.05
    de_range: float = 0.5
    width: float = 1.0
    gain: float = 1.0e6
    sigma: float = 1.0e-6
    w_max: float = 500.0
    n_floor: float = 0.1
    k_s: float | tuple[float, ...] = 2000.0
    k_r: float | tuple[float, ...] = 2.0
    phi: float | tuple[float, ...] = 0.02
    eq_limit: float | None = 0.5
    noise_ref: float | None = 5.0e-3
    noise_tau: float = 0.1
    learn: bool = True
    disturbance_feedforward: str | bool = "auto"



class NNNTSMCPolicy(ControllerPolicy):
    """Neural-network non-singular terminal sliding mode control.

    Control law (``e = q − q_d``, γ = p/q, B = diag β)::

        s    = e + B⁻¹ sig^γ(ė)
        τ    = M0(q)[q̈_d − a_eq − u_s] + C0(q, q̇) q̇ + G0(q)
        a_eq = clip((1/γ) B sig^{2−γ}(ė), ±κ|ė|/Δt)      (κ = eq_limit; None: no clip)
        u_s  = Ŵᵀ h(z) + K_s s + k_r tanh(s / φ),      z_i = [e_i, ė_i]

    The clip is the sampled-data guard: ``(1/γ)B sig^{2−γ}`` has an infinite slope at ė = 0
    and, held over a control period, would reverse ė every step (a limit cycle of the
    torque); where the continuous law is realizable within one period it is unchanged.

    With M = M0 the closed loop is ``ṡ = N(ė)(M0⁻¹ρ − u_s)``, ``N = γ B⁻¹ diag|ė|^{γ−1}``;
    the network (per joint ``i``: Gaussian RBFs ``h_ij = exp(−‖z̄_i − c_j‖²/(2b²))`` on the
    normalized input ``z̄_i = [e_i/e_range, ė_i/de_range]``) approximates ``M0⁻¹ρ ≈ W*ᵀh``.

    Adaptation law (Lyapunov ``V = ½sᵀs + ½ tr(W̃ᵀΓ⁻¹W̃)``, which gives
    ``Ŵ̇_i = Γ h(z_i) N_i s_i − σ Γ Ŵ_i``), discretized by explicit Euler at the control
    period and projected onto ``‖Ŵ_i‖ ≤ w_max``::

        Ŵ_i ← Π( Ŵ_i + Δt · Γ_i (h(z_i) N̄_i(ė_i) s_i − σ Ŵ_i) ),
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
    :attr:`weights` the current ``Ŵ`` (n_envs, n, n_centres²).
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
        if not isinstance(c.learn, bool | np.bool_):
            raise ValueError(f"learn must be True or False, got {c.learn!r}")
        if isinstance(c.n_centres, bool) or not isinstance(c.n_centres, int) or c.n_centres < 2:
            raise ValueError(f"n_centres must be an integer >= 2, got {c.n_centres!r}")
        if c.noise_ref is not None and not (np.isfinite(c.noise_ref) and c.noise_ref > 0):
            raise ValueError(f"noise_ref must be None or > 0, got {c.noise_ref!r}")
        for name in ("e_range", "de_range", "width", "gain", "w_max", "noise_tau"):
            v = getattr(c, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive finite number, got {v!r}")
        if c.eq_limit is not None and not (np.isfinite(c.eq_limit) and 0 < c.eq_limit <= 1):
            raise ValueError(f"eq_limit must be None or in (0, 1], got {c.eq_limit!r}")
        for name in ("sigma", "n_floor"):
            v = getattr(c, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
        grid = np.linspace(-1.0, 1.0, c.n_centres)
        self._grid = grid
        ce, cd = np.meshgrid(grid, grid, indexing="ij")
        self.centres = np.stack([ce.ravel(), cd.ravel()], axis=1)  # (m, 2), normalized
        b = c.width * (grid[1] - grid[0])
        self._inv_2b2 = 1.0 / (2.0 * b * b)
        self._scale = np.array([c.e_range, c.de_range])
        self._scale2 = np.repeat(self._scale, n)  # (2n,): e_range for e, de_range for ė
        self.n_basis = self.centres.shape[0]
        self._W = np.zeros((0, n, self.n_basis))
        self._s_prev = np.zeros((0, n))
        self._ds2 = np.zeros((0, n))
        self._fresh = np.zeros(0, dtype=bool)
        self._any_fresh = False
        self._ema = min(1.0, self.dt / c.noise_tau)
        self._beta_over_gamma = self.beta / self.gamma
        self._gamma_over_beta = self.gamma / self.beta

    # ------------------------------------------------------------------ memory
    def _allocate(self, n_envs: int) -> None:
        self._W = np.zeros((n_envs, self.n, self.n_basis))
        self._s_prev = np.zeros((n_envs, self.n))
        self._ds2 = np.zeros((n_envs, self.n))
        self._fresh = np.ones(n_envs, dtype=bool)
        self._any_fresh = True

    def _reset_envs(self, mask: np.ndarray) -> None:
        self._W[mask] = 0.0
        self._ds2[mask] = 0.0
        self._fresh[mask] = True
        self._any_fresh = True

    @property
    def weights(self) -> np.ndarray:
        """Current network weights Ŵ, (n_envs, n, n_centres²), rad/s²."""
        return self._W.copy()

    def basis(self, e: np.ndarray, de: np.ndarray) -> np.ndarray:
        """RBF activations h(z), (B, n) inputs -> (B, n, n_centres²)."""
        # separable Gaussians on the grid: h_(jk) = g(e / e_range - c_j) g(ė / de_range - c_k),
        # both inputs in one array (B, 2n, n_centres); exponents capped at 80: far-away
        # inputs give ~1e-35, never slow subnormals
        n = e.shape[-1]
        d = (np.concatenate((e, de), axis=-1) / self._scale2)[..., None] - self._grid
        d *= d
        d *= self._inv_2b2
        np.minimum(d, 80.0, out=d)
        np.negative(d, out=d)
        g = np.exp(d, out=d)
        return (g[..., :n, :, None] * g[..., n:, None, :]).reshape(*e.shape, self.n_basis)

    # ------------------------------------------------------------------ law
    def _control(self, q, dq, q_d, dq_d, ddq_d):
        c = self.config
        e, de = q - q_d, dq - dq_d
        a = np.abs(de)
        sgn = np.sign(de)
        s = e + sgn * a**self.gamma / self.beta  # ntsmc_surface, |ė| shared
        self._sliding = s
        if c.learn:
            h = self.basis(e, de)
            u_s = np.einsum("bjm,bjm->bj", self._W, h)
            u_s += self.k_s * s
        else:  # nn-off: the network is disabled, Ŵ stays 0
            u_s = self.k_s * s
        u_s += self.k_r * np.tanh(s / self.phi)
        # equivalent control (q/p) β sig^{2-γ}(ė), capped at κ|ė|/Δt (both have ė's sign)
        a_eq = self._beta_over_gamma * a ** (2.0 - self.gamma)
        if c.eq_limit is not None:
            np.minimum(a_eq, (c.eq_limit / self.dt) * a, out=a_eq)
        v = ddq_d - sgn * a_eq - u_s
        tau = self.model.inverse_dynamics(q, dq, v)  # M0 v + C0 q̇ + G0 (RNEA)
        if not c.learn:
            return tau
        # weight law, explicit Euler over one control period, then norm projection
        n_bar = self._gamma_over_beta * np.maximum(a, c.n_floor) ** (self.gamma - 1.0)
        if c.noise_ref is not None:
            if self._any_fresh:  # first step of an episode: no Δs yet
                fresh = self._fresh[:, None]
                ds = np.where(fresh, 0.0, s - self._s_prev)
                self._ds2 += np.where(fresh, 0.0, self._ema * (ds * ds - self._ds2))
            else:
                ds = s - self._s_prev
                self._ds2 += self._ema * (ds * ds - self._ds2)
            rate = (self.dt * c.gain) / (1.0 + self._ds2 / c.noise_ref**2)
        else:
            rate = np.full_like(s, self.dt * c.gain)
        self._s_prev = s
        if self._any_fresh:
            self._fresh[:] = False
            self._any_fresh = False
        step = h * (n_bar * s)[:, :, None]
        if c.sigma > 0.0:
            step -= c.sigma * self._W
        W = self._W + rate[:, :, None] * step
        nrm2 = np.einsum("bjm,bjm->bj", W, W)
        if nrm2.max() > c.w_max**2:
            W *= np.minimum(1.0, c.w_max / np.sqrt(np.maximum(nrm2, 1e-300)))[:, :, None]
        self._W = W
        return tau
