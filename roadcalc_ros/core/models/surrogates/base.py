"""The tire-surrogate protocol: what the two-step procedure asks of a model of system B.

M. Burger, "Calculating road input data for vehicle simulation", Multibody Syst. Dyn. 2013,
eqs. 45-47. A surrogate sits between the spindle of wheel j (motion ``qR, vR, aR``, 6-vectors
``[x, y, z, rx, ry, rz]`` in road axes) and the virtual road ``u_j``; it has a body state
``(qB, vB)`` (6 + 6 per wheel) and loads the spindle with (eq. 46)

    V = -K_B (qR - qB) - D_B (vR - vB) + M~ aR

for every model of this protocol: the spindle side is the linear spring-damper ``K_B, D_B``
(diagonal, > 0) and the hub mass ``M~``. What differs between models is the road side of
eq. 45, ``M qB'' = K_B (qR - qB) + D_B (vR - vB) + F_U(qB, u)``: the force ``F_U`` of the road
on the body (the paper's ``-K_U (qB - u)``; progressive with lift-off in the nonlinear model).

Like scipy's ``OdeSolver`` base (``scipy/integrate/_ivp/base.py``): one small contract here,
one module per model (:mod:`.diagonal`: the paper's; :mod:`.nonlinear`). A model is a subclass
of :class:`Surrogate` decorated with :func:`register`; the optional top-level ``model:`` key of
the surrogate YAML selects it (:func:`roadcalc_ros.core.models.surrogates.from_config`).
Adding a model is one module plus a test; the procedure (``method.twostep``, system AB
``method.coupled``, the study, ``roadcalc invert/simulate/run``, ``inversion_node``) takes any
Surrogate.

What a subclass provides (abstract below) and what it inherits:

* ``name``, ``params_type``, ``config_blocks`` (class attributes), ``from_config`` /
  ``to_config``;
* ``inverter(wheel, h)``: the streaming inversion of eqs. 45 + 47 (an :class:`Inverter`);
* ``simulate(wheel, ...)``: system B forward with the spindle motion given;
* ``road_force(q_b, u)``: ``F_U`` of the four wheels (what system AB needs besides eq. 46);
* ``rest_state`` (eq. 45 at rest on a road), ``static_compliance`` and, for a nonlinear road
  spring, ``static_sag_excess`` (where a car stands on the road);
* ``index()``: the differential index of the inversion DAE.
* inherited: ``spindle_load`` (eq. 46), ``start_state`` (eq. 47, the inversion's start),
  ``invert`` (the four wheels through ``inverter``), ``coupled_terms``.

Arrays: wheel axis first, wheels ``fl, fr, rl, rr``; SI units. Core: numpy only.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, ClassVar, Mapping

import numpy as np

__all__ = ["WHEELS", "Surrogate", "Inverter", "CoupledTerms", "DriveInversion", "register",
           "registered", "as_surrogate"]

WHEELS = ("fl", "fr", "rl", "rr")

#: name -> model class (:func:`register`)
_MODELS: dict[str, type["Surrogate"]] = {}


def register(cls: type["Surrogate"]) -> type["Surrogate"]:
    """Class decorator: make ``cls`` selectable by ``model: <cls.name>`` in the surrogate YAML."""
    if not (isinstance(cls, type) and issubclass(cls, Surrogate)) or not cls.name:
        raise TypeError("register: expected a Surrogate subclass with a non-empty 'name'")
    _MODELS[cls.name] = cls
    return cls


def registered() -> dict[str, type["Surrogate"]]:
    """The registered models, name -> class (a copy)."""
    return dict(_MODELS)


class Inverter:
    """Streaming inversion of one wheel (eqs. 45 + 47, unknown ``u``): window in, profile out.

    ``push(q_r, v_r, a_r, wrench)`` takes m >= 0 samples (arrays (m, 6)) and returns
    ``(first_index, u)``, the profile samples that are final now; the state (surrogate body,
    interpolation stencil) is carried to the next window. The output lags ``lag`` samples
    behind the input; ``finish()`` flushes them. Concatenated, the output does not depend on
    the window lengths (to rounding). Subclasses implement the four methods and properties.
    """

    #: samples the output lags behind the input (until ``finish``)
    lag: int = 0

    @property
    def min_samples(self) -> int:
        """Samples a drive needs at least."""
        raise NotImplementedError

    @property
    def samples_received(self) -> int:
        """Samples pushed so far."""
        raise NotImplementedError

    def push(self, q_r, v_r, a_r, wrench) -> tuple[int, np.ndarray]:
        raise NotImplementedError

    def finish(self) -> tuple[int, np.ndarray]:
        raise NotImplementedError

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """``(q_b, v_b)`` (j, 6) of the j samples returned so far."""
        raise NotImplementedError

    def unmatched(self) -> np.ndarray:
        """(j,) bool: samples returned so far whose load the model cannot reproduce by any road
        (e.g. lift-off: the load would need a pulling road); all False for a linear model."""
        return np.zeros(self.state()[0].shape[0], dtype=bool)

    @property
    def state_offset(self) -> int:
        """Sample index of ``state()[0]`` (> 0 after :meth:`release_states`)."""
        return 0

    def release_states(self) -> None:
        """Forget the kept ``state()`` / ``unmatched()`` rows of the samples returned so far
        (a long stream then holds only what later windows need); :attr:`state_offset` says
        where ``state()`` starts afterwards. The default keeps everything (offset 0)."""


@dataclass
class DriveInversion:
    """Result of :meth:`Surrogate.invert`, arrays (4, n, 6) unless stated.

    u : virtual road profiles [m, rad]; q_b, v_b : surrogate body state; residual : eq. 47
    residual ``V - v_REF`` [N, N m]; unmatched : (4, n) bool (:meth:`Inverter.unmatched`)
    """

    t: np.ndarray
    u: np.ndarray
    q_b: np.ndarray
    v_b: np.ndarray
    residual: np.ndarray
    unmatched: np.ndarray


@dataclass(frozen=True)
class CoupledTerms:
    """What system AB (eq. 38) needs of the four surrogates besides the vehicle.

    ``k_body, d_body, hub_mass, mass`` (4, 6): eq. 46 (the algebraic loop with the spindle
    acceleration ``aR = a0 + G V``, solved by AB) and the body inertia of eq. 45;
    ``road_force(q_b, u)`` (4, 6) -> (4, 6): ``F_U`` of eq. 45; ``k_road`` (4, 6) when
    ``F_U = K_U (u - qB)`` exactly (AB then runs its scalar fast path), else None.

    A model whose load or state equations are not of eq. 45/46's form (the contact surrogate:
    the load from slip states, :mod:`.contact`) gives them instead: ``load_state(q_r, v_r,
    q_b, v_b)`` (4, 6) the load without its ``M~ aR`` term (default eq. 46's
    ``-K_B (qR - qB) - D_B (vR - vB)``) and ``body_rate(q_r, v_r, q_b, v_b, u) -> (q_b', v_b')``
    (default ``(v_b, eq. 45)``); AB solves ``(I - M~ G) V = load_state + M~ a0`` either way.
    """

    k_body: np.ndarray
    d_body: np.ndarray
    hub_mass: np.ndarray
    mass: np.ndarray
    road_force: Callable[[np.ndarray, np.ndarray], np.ndarray]
    k_road: np.ndarray | None = None
    load_state: Callable | None = None
    body_rate: Callable | None = None


class Surrogate:
    """A tire-surrogate model for the four wheels (module docstring).

    Parameters
    ----------
    params : mapping wheel -> ``params_type``
        One parameter object per wheel; each has at least the 6-vectors ``mass``, ``k_body``,
        ``d_body``, ``hub_mass`` (eqs. 45-46) and ``to_dict()``.
    """

    #: registry key, the value of ``model:`` in the surrogate YAML
    name: ClassVar[str] = ""
    #: class of the per-wheel parameters
    params_type: ClassVar[type] = object
    #: top-level YAML blocks of this model besides ``surrogate`` / ``wheels`` (a file without
    #: ``model:`` that has one of them selects this model)
    config_blocks: ClassVar[tuple[str, ...]] = ()
    #: the model's YAML has DESIGN's diagonal ``surrogate:`` block (False: only its own blocks)
    diagonal_block: ClassVar[bool] = True

    def __init__(self, params: Mapping[str, Any]):
        if not isinstance(params, Mapping) or any(
                not isinstance(params.get(w), self.params_type) for w in WHEELS):
            raise ValueError(f"{type(self).__name__}: 'params' must map each of "
                             f"{', '.join(WHEELS)} to {self.params_type.__name__}")
        self.params = {w: params[w] for w in WHEELS}

    def __repr__(self) -> str:
        return f"<{type(self).__name__} model {self.name!r}>"

    # ---- configuration ----------------------------------------------------------------
    @classmethod
    def from_config(cls, config: Mapping) -> "Surrogate":
        """From the surrogate YAML content (``surrogate:``, ``wheels:``, the model's blocks)."""
        raise NotImplementedError

    def to_config(self) -> dict:
        """The YAML content that :meth:`from_config` reads back (``model:`` included)."""
        raise NotImplementedError

    # ---- per-wheel equations -----------------------------------------------------------
    def _stack(self, key: str) -> np.ndarray:
        return np.stack([np.asarray(getattr(self.params[w], key), dtype=float) for w in WHEELS])

    def spindle_load(self, wheel: str, q_r, v_r, a_r, q_b, v_b) -> np.ndarray:
        """Eq. 46 for one wheel, arrays (..., 6): ``V = -K_B (qR - qB) - D_B (vR - vB) + M~ aR``."""
        p = self.params[wheel]
        return -p.k_body * (q_r - q_b) - p.d_body * (v_r - v_b) + p.hub_mass * a_r

    def start_state(self, q_r0, v_r0, a_r0, wrench0) -> tuple[np.ndarray, np.ndarray]:
        """The inversion's start (4, 6) each: the steady state the first sample implies,
        ``vB = vR`` and eq. 47, ``qB = qR + (v_REF - M~ aR) / K_B``."""
        q_r0, v_r0, a_r0, w0 = (np.asarray(a, dtype=float) for a in (q_r0, v_r0, a_r0, wrench0))
        kb, mt = self._stack("k_body"), self._stack("hub_mass")
        return q_r0 + (w0 - mt * a_r0) / kb, v_r0.copy()

    def rest_state(self, q_r0, v_r0, a_r0, u0) -> tuple[np.ndarray, np.ndarray]:
        """Start on a known road (4, 6) each: ``vB = vR`` and eq. 45 at rest relative to the
        spindle, ``K_B (qR - qB) + F_U(qB, u0) = M aR`` (a vehicle whose loads are unknown)."""
        raise NotImplementedError

    def moved_state(self, q_b, v_b, dq_r, dv_r) -> tuple[np.ndarray, np.ndarray]:
        """The body state (4, 6) each moved with the spindles by ``dq_r, dv_r`` (4, 6) (a
        variant started in the reference's posture): ``qB + dq_r, vB + dv_r`` for a body in
        spindle coordinates."""
        return np.asarray(q_b, dtype=float) + dq_r, np.asarray(v_b, dtype=float) + dv_r

    def static_compliance(self) -> np.ndarray:
        """(4,) [m/N]: vertical compliance of the surrogate standing on the road, at zero load
        (eqs. 45-46 at rest, zero rest-length springs; the diagonal model: 1/K_B + 1/K_U).

        The spindle stands ``sag(Fz) = Fz * static_compliance() + static_sag_excess(Fz)``
        below the road height ``u_z`` under a static vertical load ``Fz``.
        """
        raise NotImplementedError

    def static_sag_excess(self, fz) -> np.ndarray:
        """(4,) [m]: the static sag under the vertical loads ``fz`` (4,) [N] beyond
        ``fz * static_compliance()`` (a nonlinear road spring); zero for a linear model."""
        return np.zeros(4)

    def road_force(self, q_b, u) -> np.ndarray:
        """``F_U`` of eq. 45 for the four wheels: (4, 6) body positions and roads -> (4, 6)."""
        raise NotImplementedError

    def coupled_terms(self) -> CoupledTerms:
        """What system AB needs (:class:`CoupledTerms`; ``k_road`` None: generic path)."""
        return CoupledTerms(k_body=self._stack("k_body"), d_body=self._stack("d_body"),
                            hub_mass=self._stack("hub_mass"), mass=self._stack("mass"),
                            road_force=self.road_force)

    def index(self) -> int:
        """Differential index of the inversion DAE (eqs. 45 + 47 in ``(qB, vB, u)``; in contact)."""
        raise NotImplementedError

    # ---- inversion and forward simulation -----------------------------------------------
    def inverter(self, wheel: str, sample_period: float, *, substeps: int = 16,
                 stencil: int = 8) -> Inverter:
        """Streaming inversion of one wheel (:class:`Inverter`)."""
        raise NotImplementedError

    def simulate(self, wheel: str, t, q_r, v_r, a_r, u, x0=None, *, substeps: int = 16,
                 stencil: int = 8):
        """System B of one wheel forward (eq. 45, spindle motion given): a result with
        ``wrench`` (eq. 46), ``q_b``, ``v_b`` (n, 6); ``x0 = (q_b0, v_b0)`` or the rest state."""
        raise NotImplementedError

    def invert(self, t, q_r, v_r, a_r, wrench, *, substeps: int = 16,
               stencil: int = 8) -> DriveInversion:
        """All four wheels through :meth:`inverter` (arrays (4, n, 6)); errors name the wheel."""
        t = np.asarray(t, dtype=float)
        n = t.size
        if t.ndim != 1 or n < 2 or not np.all(np.isfinite(t)):
            raise ValueError(f"invert: 't' must be finite of shape (n,), n >= 2, got shape "
                             f"{t.shape}")
        h = (t[-1] - t[0]) / (n - 1)
        dev = np.abs(np.diff(t) - h)
        if not h > 0 or np.any(dev > 1e-3 * h):
            raise ValueError(f"invert: 't' must be increasing and uniform (step at index "
                             f"{int(np.argmax(dev)) + 1})")
        arrs = [np.asarray(a, dtype=float) for a in (q_r, v_r, a_r, wrench)]
        for name, a in zip(("q_r", "v_r", "a_r", "wrench"), arrs):
            if a.shape != (4, n, 6):
                raise ValueError(f"invert: '{name}' must have shape (4, {n}, 6), got {a.shape}")
        out = {k: np.empty((4, n, 6)) for k in ("u", "q_b", "v_b", "residual")}
        unmatched = np.zeros((4, n), dtype=bool)
        for j, w in enumerate(WHEELS):
            try:
                inv = self.inverter(w, h, substeps=substeps, stencil=stencil)
                _, u_head = inv.push(*(a[j] for a in arrs))
                _, u_tail = inv.finish()
            except ValueError as exc:
                raise ValueError(f"wheel {w}: {exc}") from None
            out["u"][j] = np.concatenate([u_head, u_tail])
            out["q_b"][j], out["v_b"][j] = inv.state()
            unmatched[j] = inv.unmatched()
            out["residual"][j] = self.spindle_load(w, arrs[0][j], arrs[1][j], arrs[2][j],
                                                   out["q_b"][j], out["v_b"][j]) - arrs[3][j]
        return DriveInversion(t=t, unmatched=unmatched, **out)


def as_surrogate(obj) -> Surrogate:
    """``obj`` if it is a Surrogate; a mapping wheel -> per-wheel parameters of a registered
    model gives that model (``{w: SurrogateParams}`` the diagonal one)."""
    if isinstance(obj, Surrogate):
        return obj
    if isinstance(obj, Mapping) and all(w in obj for w in WHEELS):
        kinds = {type(obj[w]) for w in WHEELS}
        for cls in _MODELS.values():
            if kinds == {cls.params_type}:
                return cls(obj)
    raise ValueError("expected a Surrogate or a mapping of each of fl, fr, rl, rr to the "
                     "parameters of a registered surrogate model")
