"""System A: three-dimensional multibody vehicle model up to the spindles, without tires.

Paper §3.2 ("VehicleRef", built in ADAMS there).  Bodies (absolute coordinates, Newton-Euler):

* chassis (sprung mass) - rigid body, 6 DoF;
* four wheel carriers ``fl, fr, rl, rr`` - rigid bodies, 6 DoF each, attached to the chassis by
  a force element per wheel: along the chassis z axis the suspension (linear spring with preload,
  progressive bump and rebound stops, damper with separate compression / rebound rates, anti-roll
  bar coupling left and right), in the other five directions bushing springs/dampers;
* four wheels spinning about the carrier y axis (spin angle and rate relative to the carrier,
  spin inertia; the wheel's non-spin inertia is lumped into the carrier);
* a driver: PI controller on the chassis forward speed that puts an internal torque between rear
  carrier and rear wheel (half each), with a torque limit and conditional integration.

The only external input is ``wrench`` (4, 6): the spindle loads, force and torque that the tire
exerts on the spindle at the wheel centre, in road-frame axes (DESIGN.md).  The torque component
about the carrier's spin axis acts on the wheel, the rest is carried by the bearing.

State vector x (n_state = 69)::

    x[ 0:15]  P   (5, 3) road-frame positions of chassis CG and carrier (= wheel) centres [m]
    x[15:30]  eta (5, 3) ZYX Cardan angles [roll, pitch, yaw] of the 5 bodies [rad]
    x[30:45]  V   (5, 3) road-frame velocities [m/s]
    x[45:60]  W   (5, 3) body-frame angular velocities [rad/s]
    x[60:64]  alpha (4,) wheel spin angle relative to its carrier [rad]
    x[64:68]  Omega (4,) wheel spin rate relative to its carrier [rad/s]
    x[68]     zi   integrator state of the speed controller [m]

Orientation R = Rz(yaw) Ry(pitch) Rx(roll) (body to road), so large yaw is exact; the Cardan angles
are singular only at pitch = ±90°.

Spindle state (``spindle_state``), 6-vectors [x, y, z, rx, ry, rz] per wheel: wheel-centre
position in the road frame, and the carrier's Cardan angles [roll, pitch + alpha, yaw] (ry includes
the spin angle); velocity and acceleration are the exact first and second time derivatives of
these coordinates (Cardan-angle rates, not angular velocities).  For the small roll/pitch angles of
a straight drive these are rotations about the road axes (DESIGN.md).

Parameters: config/vehicles/ref.yaml (typical textbook magnitudes - Gillespie, *Fundamentals of
Vehicle Dynamics*; Rill, *Road Vehicle Dynamics*; Mitschke & Wallentowitz, *Dynamik der
Kraftfahrzeuge* - and values marked as assumed; the header there says which is which).

Use: ``integrate_fixed(model, t0, x0, h, n, wrench_fn)`` (classical RK4) couples the model to a
state-dependent load (tires); ``roadcalc_ros.core.method.step1`` drives it with sampled loads.
Step 1's drift guidance enters through the optional ``chassis_wrench`` / ``wheel_torque``
arguments of :meth:`VehicleModel.rhs`; system A itself has ``wrench`` as its only input.
"""
from __future__ import annotations

import math

import numpy as np

from roadcalc_ros.core.models.vehicle_params import WHEELS, VehicleParams

__all__ = ["VehicleModel", "integrate_fixed", "rk4_step", "VehicleParams", "WHEELS",
           "euler_rates", "euler_accelerations", "rotation_zyx"]

_PARTNER = np.array([1, 0, 3, 2])        # left/right partner wheel (anti-roll bar)
_PARTNER_L = (1, 0, 3, 2)
_N_STATE = 69
_SL_P, _SL_ETA, _SL_V, _SL_W = slice(0, 15), slice(15, 30), slice(30, 45), slice(45, 60)
_SL_ALPHA, _SL_OMEGA, _I_ZI = slice(60, 64), slice(64, 68), 68
_VI, _VJ = np.array([2, 0, 1]), np.array([1, 2, 0])   # vee(A - A^T) = A[_VI, _VJ] - A[_VJ, _VI]
_C1, _C2 = np.array([1, 2, 0]), np.array([2, 0, 1])   # a x b = a[_C1] b[_C2] - a[_C2] b[_C1]


def rotation_zyx(eta: np.ndarray) -> np.ndarray:
    """Rotation matrices body → road, R = Rz(yaw) Ry(pitch) Rx(roll).

    Parameters
    ----------
    eta : ndarray (..., 3)
        [roll, pitch, yaw] in rad.

    Returns
    -------
    R : ndarray (..., 3, 3)
    """
    eta = np.asarray(eta, dtype=float)
    c = np.cos(eta)
    s = np.sin(eta)
    cf, ct, cp = c[..., 0], c[..., 1], c[..., 2]
    sf, st, sp = s[..., 0], s[..., 1], s[..., 2]
    R = np.empty(eta.shape[:-1] + (3, 3))
    R[..., 0, 0] = cp * ct
    R[..., 0, 1] = cp * st * sf - sp * cf
    R[..., 0, 2] = cp * st * cf + sp * sf
    R[..., 1, 0] = sp * ct
    R[..., 1, 1] = sp * st * sf + cp * cf
    R[..., 1, 2] = sp * st * cf - cp * sf
    R[..., 2, 0] = -st
    R[..., 2, 1] = ct * sf
    R[..., 2, 2] = ct * cf
    return R


def euler_rates(eta: np.ndarray, w: np.ndarray) -> np.ndarray:
    """ZYX Cardan-angle rates from body angular velocity.

    phi' = wx + (wy sin(phi) + wz cos(phi)) tan(theta); theta' = wy cos(phi) - wz sin(phi);
    psi' = (wy sin(phi) + wz cos(phi)) / cos(theta).

    Parameters
    ----------
    eta, w : ndarray (..., 3)
        Angles [rad] and body-frame angular velocity [rad/s].

    Returns
    -------
    eta_dot : ndarray (..., 3)
    """
    sf, cf = np.sin(eta[..., 0]), np.cos(eta[..., 0])
    ct, tt = np.cos(eta[..., 1]), np.tan(eta[..., 1])
    s = w[..., 1] * sf + w[..., 2] * cf
    out = np.empty(np.broadcast_shapes(eta.shape, w.shape))
    out[..., 0] = w[..., 0] + s * tt
    out[..., 1] = w[..., 1] * cf - w[..., 2] * sf
    out[..., 2] = s / ct
    return out


def euler_accelerations(eta: np.ndarray, w: np.ndarray, w_dot: np.ndarray) -> np.ndarray:
    """Second time derivative of the ZYX Cardan angles (time derivative of :func:`euler_rates`).

    Parameters
    ----------
    eta, w, w_dot : ndarray (..., 3)
        Angles [rad], body angular velocity [rad/s] and its derivative [rad/s^2].

    Returns
    -------
    eta_ddot : ndarray (..., 3)
    """
    sf, cf = np.sin(eta[..., 0]), np.cos(eta[..., 0])
    ct, tt = np.cos(eta[..., 1]), np.tan(eta[..., 1])
    s = w[..., 1] * sf + w[..., 2] * cf
    phid = w[..., 0] + s * tt
    thd = w[..., 1] * cf - w[..., 2] * sf
    sd = w_dot[..., 1] * sf + w_dot[..., 2] * cf + phid * thd      # d/dt of s
    out = np.empty(np.broadcast_shapes(eta.shape, w.shape))
    out[..., 0] = w_dot[..., 0] + sd * tt + s * thd / ct ** 2
    out[..., 1] = w_dot[..., 1] * cf - w_dot[..., 2] * sf - phid * s
    out[..., 2] = sd / ct + s * tt * thd / ct
    return out


class VehicleModel:
    """System A of the paper: full 3-D vehicle up to the spindles (see module docstring).

    Parameters
    ----------
    params : dict or VehicleParams
        Merged vehicle parameters (``config/vehicles/*.yaml`` after overlay resolution).
    target_speed : float
        Target forward speed of the driver (PI speed controller) [m/s], >= 0.

    Attributes
    ----------
    n_state : int
        Length of the state vector (69).
    state_names : list of str
        Name of each state component.
    params : VehicleParams
    """

    n_state = _N_STATE

    def __init__(self, params, *, target_speed: float):
        if isinstance(params, dict):
            params = VehicleParams.from_dict(params)
        if not isinstance(params, VehicleParams):
            raise ValueError(f"VehicleModel: 'params' must be a dict or VehicleParams, "
                             f"got {type(params).__name__}")
        try:
            target_speed = float(target_speed)
        except (TypeError, ValueError):
            raise ValueError(f"VehicleModel: 'target_speed' must be a number, "
                             f"got {target_speed!r}") from None
        if not math.isfinite(target_speed) or target_speed < 0.0:
            raise ValueError(f"VehicleModel: 'target_speed' must be finite and >= 0, "
                             f"got {target_speed!r}")
        self.params = p = params
        self.target_speed = target_speed
        self.state_names = self._make_state_names()
        self.g = p.gravity
        a, L = p.cg_to_front_axle, p.wheelbase
        axles = [p.front, p.front, p.rear, p.rear]
        side = np.array([1.0, -1.0, 1.0, -1.0])
        # design wheel-centre positions in chassis axes relative to the CG [m]
        self.r0 = np.array([[a if j < 2 else a - L, side[j] * axles[j].track / 2.0,
                             axles[j].wheel_radius - p.cg_height] for j in range(4)])
        self.m_u = np.array([ax.unsprung_mass for ax in axles])                  # kg
        self.m = np.concatenate(([p.chassis_mass], self.m_u))                  # (5,) kg
        self.I = np.vstack([p.chassis_inertia] + [ax.carrier_inertia for ax in axles])  # (5,3)
        self.I_s = np.array([ax.wheel_spin_inertia for ax in axles])           # kg m^2
        self.R_w = np.array([ax.wheel_radius for ax in axles])                 # m
        self.k_s = np.array([ax.spring_rate for ax in axles])                  # N/m
        self.F0 = np.array([ax.spring_preload for ax in axles])                # N
        self.c_comp = np.array([ax.damper_compression for ax in axles])        # N s/m
        self.c_reb = np.array([ax.damper_rebound for ax in axles])             # N s/m
        self.s_bump = np.array([ax.bump_stop_clearance for ax in axles])       # m
        self.s_reb = np.array([ax.rebound_stop_clearance for ax in axles])     # m
        self.k1 = np.array([ax.stop_linear for ax in axles])                   # N/m
        self.k3 = np.array([ax.stop_cubic for ax in axles])                    # N/m^3
        self.k_arb = np.array([ax.antiroll_rate for ax in axles])              # N/m
        kb = np.array([ax.bushing_stiffness for ax in axles])                  # (4,5)
        db = np.array([ax.bushing_damping for ax in axles])
        self.k_xy, self.c_xy = kb[:, :2], db[:, :2]
        self.k_rot, self.c_rot = kb[:, 2:], db[:, 2:]
        # per-direction spring/damper rates in chassis axes [x, y, z]: bushings x, y, suspension z
        self._K3 = np.column_stack((self.k_xy, self.k_s))
        self._C3 = np.column_stack((self.c_xy, self.c_reb))
        self.dc_bump = self.c_comp - self.c_reb             # extra rate in bump [N s/m]
        self.drive_share = np.array([0.0, 0.0, 0.5, 0.5])                      # rear-wheel drive
        self._aero = 0.5 * p.air_density * p.drag_area                         # kg/m
        self._m3 = self.m[:, None]
        self._gvec = np.zeros((5, 3))
        self._gvec[:, 2] = -self.g * self.m                                    # weights [N]
        self._z_wc_design = float(np.mean(self.R_w))          # m
        # plain-float copies for the scalar rhs
        self._r0l = self.r0.tolist()
        self._Ich = [float(v) for v in p.chassis_inertia]
        self._wheel_pars = [
            tuple(float(v) for v in (
                self.k_xy[j, 0], self.k_xy[j, 1], self.k_s[j], self.c_xy[j, 0], self.c_xy[j, 1],
                self.c_reb[j], self.dc_bump[j], self.F0[j], self.k_arb[j], self.s_bump[j],
                self.s_reb[j], self.k1[j], self.k3[j], *(0.5 * self.k_rot[j]),
                *(0.5 * self.c_rot[j]),
                self.m_u[j], *self.I[j + 1], self.I_s[j], self.drive_share[j]))
            for j in range(4)]

    # ------------------------------------------------------------------ helpers
    @staticmethod
    def _make_state_names():
        bodies = ["chassis"] + [f"carrier_{w}" for w in WHEELS]
        names = []
        for grp, comps in (("pos", "xyz"), ("ang", ("roll", "pitch", "yaw")),
                           ("vel", "xyz"), ("omega", "xyz")):
            for b in bodies:
                names += [f"{b}.{grp}_{c}" for c in comps]
        names += [f"wheel_{w}.spin_angle" for w in WHEELS]
        names += [f"wheel_{w}.spin_rate" for w in WHEELS]
        names.append("driver.integrator")
        return names

    def _check_state(self, x, name="x"):
        x = np.asarray(x, dtype=float)
        if x.shape[-1:] != (self.n_state,):
            raise ValueError(f"VehicleModel: '{name}' must have last dimension {self.n_state}, "
                             f"got shape {x.shape}")
        return x

    def drive_torque(self, x) -> float:
        """Total rear drive torque of the PI driver [N m] (eq.: T = kp e + ki zi, limited)."""
        p = self.params
        psi = x[17]
        e = self.target_speed - (x[30] * math.cos(psi) + x[31] * math.sin(psi))
        T = p.kp * e + p.ki * x[_I_ZI]
        return min(max(T, -p.torque_limit), p.torque_limit)

    # ------------------------------------------------------------------ dynamics
    def _rhs_vectorised(self, t, x, wrench, chassis_wrench=None, wheel_torque=None):
        """Numpy-vectorised twin of :meth:`rhs` (same equations; reference for the tests).

        Parameters
        ----------
        t : float
            Time [s] (the model is autonomous; kept for the ODE signature).
        x : ndarray (n_state,)
        wrench : ndarray (4, 6)
            Spindle loads fl, fr, rl, rr: [Fx, Fy, Fz, Mx, My, Mz] in road axes at the wheel
            centres [N, N m].
        chassis_wrench : ndarray (6,), optional
            Additional force/torque on the chassis at its CG in road axes (used by step 1's drift
            guidance; not part of system A).

        Returns
        -------
        xdot : ndarray (n_state,)
        """
        p = self.params
        W_ = np.asarray(wrench, dtype=float)
        if W_.shape != (4, 6):
            raise ValueError(f"VehicleModel.rhs: 'wrench' must have shape (4, 6), got {W_.shape}")
        P, eta, V, W = x[:60].reshape(4, 5, 3)
        Om = x[_SL_OMEGA]
        # rotation matrices body -> road, R = Rz(psi) Ry(theta) Rx(phi), all 5 bodies
        c = np.cos(eta)
        s = np.sin(eta)
        cf, ct, cp = c.T
        sf, st, sp = s.T
        cpst = cp * st
        spst = sp * st
        R = np.empty((5, 3, 3))
        R[:, 0, 0] = cp * ct
        R[:, 0, 1] = cpst * sf - sp * cf
        R[:, 0, 2] = cpst * cf + sp * sf
        R[:, 1, 0] = sp * ct
        R[:, 1, 1] = spst * sf + cp * cf
        R[:, 1, 2] = spst * cf - cp * sf
        R[:, 2, 0] = -st
        R[:, 2, 1] = ct * sf
        R[:, 2, 2] = ct * cf
        Rch = R[0]
        Rc = R[1:]
        wch = W[0]
        # carrier translation in chassis axes: rho = Rch^T (p_c - p_ch), d = rho - r0
        rho = (P[1:] - P[0]) @ Rch
        d = rho - self.r0
        # its rate: d' = Rch^T (v_c - v_ch) - w_ch x rho
        skw = np.array([[0.0, -wch[2], wch[1]], [wch[2], 0.0, -wch[0]], [-wch[1], wch[0], 0.0]])
        dd = (V[1:] - V[0]) @ Rch - rho @ skw.T
        # bushings x, y: F = -k d - c d'; suspension z (d_z > 0 = bump): linear spring and the
        # rebound damper rate here, the rest below   [N, chassis axes, force on the carrier]
        F = -(self._K3 * d + self._C3 * dd)
        dz = d[:, 2]
        dzd = dd[:, 2]
        fz = self.F0 + self.dc_bump * np.maximum(dzd, 0.0) + self.k_arb * (dz - dz[_PARTNER])
        ovb = dz - self.s_bump                          # bump-stop penetration if > 0 [m]
        ovr = -dz - self.s_reb                          # rebound-stop penetration if > 0 [m]
        if np.maximum(ovb, ovr).max() > 0.0:            # progressive stops F = k1 s + k3 s^3
            db_ = np.maximum(ovb, 0.0)
            dr_ = np.maximum(ovr, 0.0)
            fz = fz + self.k1 * (db_ - dr_) + self.k3 * (db_ ** 3 - dr_ ** 3)
        F[:, 2] -= fz
        # rotational bushings: R_rel = Rch^T Rc, theta = vee(skew(R_rel)), theta' = J w_rel,
        # J = (tr(R_rel) I - R_rel^T) / 2, w_rel = w_c - R_rel^T w_ch (carrier axes);
        # torque on the carrier tau_c = -J^T (K theta + C theta')
        Rrel = Rch.T @ Rc
        th = 0.5 * (Rrel[:, _VI, _VJ] - Rrel[:, _VJ, _VI])
        w_rel = W[1:] - wch @ Rrel
        tr = Rrel.trace(axis1=1, axis2=2)[:, None]
        thd = 0.5 * (tr * w_rel - (w_rel[:, None, :] @ Rrel)[:, 0, :])
        gen = self.k_rot * th + self.c_rot * thd
        tau_c = 0.5 * ((Rrel @ gen[:, :, None])[:, :, 0] - tr * gen)
        # forces in road axes: carriers F_road + tire + weight, chassis -sum F_road + weight
        F_road = F @ Rch.T
        Fb = self._gvec.copy()
        Fb[1:] += F_road + W_[:, :3]
        Fb[0] -= F_road.sum(axis=0)
        # drive torque (internal, carrier <-> wheel): PI on forward speed, limited
        psi = eta[0, 2]
        e = self.target_speed - (V[0, 0] * math.cos(psi) + V[0, 1] * math.sin(psi))
        T_un = p.kp * e + p.ki * x[_I_ZI]
        T = min(max(T_un, -p.torque_limit), p.torque_limit)
        zi_dot = 0.0 if (T != T_un and e * T_un > 0.0) else e   # conditional integration
        # Euler equations; angular momentum h = I w (+ I_s (w_y + Omega) e_y for carriers).
        # One row-wise cross product for [rho x F (4 rows); w x h (5 rows)].
        H = self.I * W
        H[1:, 1] += self.I_s * (W[1:, 1] + Om)
        A = np.concatenate((rho, W))
        B = np.concatenate((F, H))
        C = A[:, _C1] * B[:, _C2] - A[:, _C2] * B[:, _C1]
        M = -C[4:]
        # chassis (chassis axes): reactions -F at rho and -R_rel tau_c
        M[0] -= C[:4].sum(axis=0) + (Rrel @ tau_c[:, :, None]).sum(axis=0)[:, 0]
        if self._aero > 0.0:                                    # aerodynamic drag at the CG
            Fb[0] -= self._aero * math.sqrt(V[0] @ V[0]) * V[0]
        if chassis_wrench is not None:
            Fb[0] += chassis_wrench[:3]
            M[0] += Rch.T @ chassis_wrench[3:]
        # carriers (carrier axes): tire torque Rc^T M_tire, bushing tau_c; the spin-axis part
        # tau_w of tire + drive torque goes to the wheel: I_s (w_y + Omega)' = tau_w
        Mt = (W_[:, None, 3:] @ Rc)[:, 0, :]
        T_int = self.drive_share * T                         # internal carrier <-> wheel
        if wheel_torque is not None:
            T_int = T_int + np.asarray(wheel_torque, dtype=float)
        tau_w = Mt[:, 1] + T_int
        M[1:] += Mt + tau_c
        M[1:, 1] -= tau_w
        Wd = M / self.I
        xdot = np.empty(self.n_state)
        xdot[0:15] = x[30:45]
        # Cardan-angle rates (see euler_rates)
        sw = W[:, 1] * sf + W[:, 2] * cf
        ed = xdot[15:30].reshape(5, 3)
        ed[:, 0] = W[:, 0] + sw * (st / ct)
        ed[:, 1] = W[:, 1] * cf - W[:, 2] * sf
        ed[:, 2] = sw / ct
        xdot[30:45] = (Fb / self._m3).ravel()
        xdot[45:60] = Wd.ravel()
        xdot[60:64] = Om
        xdot[64:68] = tau_w / self.I_s - Wd[1:, 1]
        xdot[_I_ZI] = zi_dot
        return xdot

    def rhs(self, t, x, wrench, chassis_wrench=None, wheel_torque=None):
        """Time derivative of the state.

        Scalar (``math``) implementation: for these 5 small bodies it is several times faster
        than numpy calls on (4, 3) arrays; :meth:`_rhs_vectorised` is the same model in numpy.

        Parameters
        ----------
        t : float
            Time [s] (the model is autonomous; kept for the ODE signature).
        x : ndarray (n_state,)
        wrench : ndarray (4, 6)
            Spindle loads fl, fr, rl, rr: [Fx, Fy, Fz, Mx, My, Mz] in road axes at the wheel
            centres [N, N m].
        chassis_wrench : ndarray (6,) or sequence of 6 floats, optional
            Additional force/torque on the chassis at its CG in road axes (used by step 1's drift
            guidance; not part of system A).
        wheel_torque : sequence of 4 floats, optional
            Additional internal torques carrier -> wheel about the spin axis [N m], added to the
            driver's (step 1's spin guidance; not part of system A).

        Returns
        -------
        xdot : ndarray (n_state,)
        """
        W_ = np.asarray(wrench, dtype=float)
        if W_.shape != (4, 6):
            raise ValueError(f"VehicleModel.rhs: 'wrench' must have shape (4, 6), got {W_.shape}")
        cw = None if chassis_wrench is None else (
            chassis_wrench.tolist() if isinstance(chassis_wrench, np.ndarray)
            else [float(v) for v in chassis_wrench])
        wt = None if wheel_torque is None else [float(v) for v in wheel_torque]
        return self._rhs_lists(np.asarray(x, dtype=float).tolist(), W_.tolist(), cw, wt)

    def _rhs_lists(self, xs, wr, cw, wt):
        """:meth:`rhs` on plain lists: state xs (>= n_state floats; extra entries ignored),
        wrench wr (4 lists of 6), chassis wrench cw (6 floats or None), wheel torques wt
        (4 floats or None).  Returns ndarray (n_state,)."""
        cos, sin = math.cos, math.sin
        p = self.params
        g = self.g
        # chassis pose, R0 = Rz(psi) Ry(theta) Rx(phi) body -> road
        px, py, pz = xs[0:3]
        phi, tht, psi = xs[15:18]
        vx, vy, vz = xs[30:33]
        wx, wy, wz = xs[45:48]
        cf, sf, ct, st, cp, sp = cos(phi), sin(phi), cos(tht), sin(tht), cos(psi), sin(psi)
        a00 = cp * ct
        a01 = cp * st * sf - sp * cf
        a02 = cp * st * cf + sp * sf
        a10 = sp * ct
        a11 = sp * st * sf + cp * cf
        a12 = sp * st * cf - cp * sf
        a20 = -st
        a21 = ct * sf
        a22 = ct * cf
        out = [0.0] * 69
        out[0:15] = xs[30:45]
        # pass 1: relative translation in chassis axes rho = R0^T (p_c - p_ch), d = rho - r0,
        # d' = R0^T (v_c - v_ch) - w_ch x rho
        r0 = self._r0l
        rho_l, d_l, dd_l = [], [], []
        for j in range(4):
            i = 3 + 3 * j
            ex, ey, ez = xs[i] - px, xs[i + 1] - py, xs[i + 2] - pz
            r_x = a00 * ex + a10 * ey + a20 * ez
            r_y = a01 * ex + a11 * ey + a21 * ez
            r_z = a02 * ex + a12 * ey + a22 * ez
            i = 33 + 3 * j
            ex, ey, ez = xs[i] - vx, xs[i + 1] - vy, xs[i + 2] - vz
            rho_l.append((r_x, r_y, r_z))
            d_l.append((r_x - r0[j][0], r_y - r0[j][1], r_z - r0[j][2]))
            dd_l.append((a00 * ex + a10 * ey + a20 * ez - (wy * r_z - wz * r_y),
                         a01 * ex + a11 * ey + a21 * ez - (wz * r_x - wx * r_z),
                         a02 * ex + a12 * ey + a22 * ez - (wx * r_y - wy * r_x)))
        # driver: PI on forward speed, limited, conditional integration
        e = self.target_speed - (vx * cp + vy * sp)
        T_un = p.kp * e + p.ki * xs[68]
        T = min(max(T_un, -p.torque_limit), p.torque_limit)
        out[68] = 0.0 if (T != T_un and e * T_un > 0.0) else e
        # chassis force (road axes) and torque (chassis axes) accumulators
        Fcx, Fcy, Fcz = 0.0, 0.0, -g * p.chassis_mass
        Mcx = Mcy = Mcz = 0.0
        pars = self._wheel_pars
        for j in range(4):
            (kx, ky, ks, cx, cy, crb, dcb, F0, karb, sb, sr, k1, k3, krx, kry, krz, crx, cry, crz,
             mu, Ix, Iy, Iz, Is, share) = pars[j]
            r_x, r_y, r_z = rho_l[j]
            dx, dy, dz = d_l[j]
            ddx, ddy, ddz = dd_l[j]
            # bushings x, y: F = -k d - c d'  [N, chassis axes, on the carrier]
            Fx = -kx * dx - cx * ddx
            Fy = -ky * dy - cy * ddy
            # suspension along chassis z (dz > 0 = bump): preload, spring, damper
            # (rebound rate + extra rate in bump), anti-roll bar, progressive stops k1 s + k3 s^3
            fz = F0 + ks * dz + crb * ddz + karb * (dz - d_l[_PARTNER_L[j]][2])
            if ddz > 0.0:
                fz += dcb * ddz
            ov = dz - sb
            if ov > 0.0:
                fz += ov * (k1 + k3 * ov * ov)
            ov = -dz - sr
            if ov > 0.0:
                fz -= ov * (k1 + k3 * ov * ov)
            Fz = -fz
            # carrier orientation Rc and R_rel = R0^T Rc
            i = 18 + 3 * j
            f_, t_, s_ = xs[i], xs[i + 1], xs[i + 2]
            cf_, sf_, ct_, st_, cp_, sp_ = cos(f_), sin(f_), cos(t_), sin(t_), cos(s_), sin(s_)
            cs_ = cp_ * st_
            ss_ = sp_ * st_
            b00 = cp_ * ct_
            b01 = cs_ * sf_ - sp_ * cf_
            b02 = cs_ * cf_ + sp_ * sf_
            b10 = sp_ * ct_
            b11 = ss_ * sf_ + cp_ * cf_
            b12 = ss_ * cf_ - cp_ * sf_
            b20 = -st_
            b21 = ct_ * sf_
            b22 = ct_ * cf_
            q00 = a00 * b00 + a10 * b10 + a20 * b20
            q01 = a00 * b01 + a10 * b11 + a20 * b21
            q02 = a00 * b02 + a10 * b12 + a20 * b22
            q10 = a01 * b00 + a11 * b10 + a21 * b20
            q11 = a01 * b01 + a11 * b11 + a21 * b21
            q12 = a01 * b02 + a11 * b12 + a21 * b22
            q20 = a02 * b00 + a12 * b10 + a22 * b20
            q21 = a02 * b01 + a12 * b11 + a22 * b21
            q22 = a02 * b02 + a12 * b12 + a22 * b22
            # rotational bushing: theta = vee(skew R_rel), theta' = J w_rel,
            # J = (tr I - R_rel^T)/2, w_rel = w_c - R_rel^T w_ch, tau_c = -J^T (K theta + C theta')
            i = 48 + 3 * j
            ox, oy, oz = xs[i], xs[i + 1], xs[i + 2]
            ux = ox - (q00 * wx + q10 * wy + q20 * wz)
            uy = oy - (q01 * wx + q11 * wy + q21 * wz)
            uz = oz - (q02 * wx + q12 * wy + q22 * wz)
            tr = q00 + q11 + q22
            # (krx.. and crx.. hold k/2 and c/2)
            gx = krx * (q21 - q12) + crx * (tr * ux - (q00 * ux + q10 * uy + q20 * uz))
            gy = kry * (q02 - q20) + cry * (tr * uy - (q01 * ux + q11 * uy + q21 * uz))
            gz = krz * (q10 - q01) + crz * (tr * uz - (q02 * ux + q12 * uy + q22 * uz))
            tcx = 0.5 * (q00 * gx + q01 * gy + q02 * gz - tr * gx)
            tcy = 0.5 * (q10 * gx + q11 * gy + q12 * gz - tr * gy)
            tcz = 0.5 * (q20 * gx + q21 * gy + q22 * gz - tr * gz)
            # chassis: reaction -F at rho, torque -R_rel tau_c (chassis axes)
            Mcx -= r_y * Fz - r_z * Fy + q00 * tcx + q01 * tcy + q02 * tcz
            Mcy -= r_z * Fx - r_x * Fz + q10 * tcx + q11 * tcy + q12 * tcz
            Mcz -= r_x * Fy - r_y * Fx + q20 * tcx + q21 * tcy + q22 * tcz
            # suspension force in road axes
            Frx = a00 * Fx + a01 * Fy + a02 * Fz
            Fry = a10 * Fx + a11 * Fy + a12 * Fz
            Frz = a20 * Fx + a21 * Fy + a22 * Fz
            Fcx -= Frx
            Fcy -= Fry
            Fcz -= Frz
            wj = wr[j]
            i = 33 + 3 * j
            out[i] = (Frx + wj[0]) / mu
            out[i + 1] = (Fry + wj[1]) / mu
            out[i + 2] = (Frz + wj[2]) / mu - g
            # tire torque in carrier axes Mt = Rc^T M; its spin-axis part + drive torque -> wheel
            mtx = b00 * wj[3] + b10 * wj[4] + b20 * wj[5]
            mty = b01 * wj[3] + b11 * wj[4] + b21 * wj[5]
            mtz = b02 * wj[3] + b12 * wj[4] + b22 * wj[5]
            T_int = share * T if wt is None else share * T + wt[j]   # carrier <-> wheel
            tau_w = mty + T_int
            # Euler: I w' = Mt + tau_c - tau_w e_y - w x h, h = I w + I_s (w_y + Omega) e_y
            Om = xs[64 + j]
            hx, hy, hz = Ix * ox, Iy * oy + Is * (oy + Om), Iz * oz
            wdx = (mtx + tcx - (oy * hz - oz * hy)) / Ix
            wdy = (tcy - T_int - (oz * hx - ox * hz)) / Iy
            wdz = (mtz + tcz - (ox * hy - oy * hx)) / Iz
            i = 48 + 3 * j
            out[i], out[i + 1], out[i + 2] = wdx, wdy, wdz
            out[60 + j] = Om
            out[64 + j] = tau_w / Is - wdy
            # Cardan-angle rates of the carrier
            sw = oy * sf_ + oz * cf_
            i = 18 + 3 * j
            out[i], out[i + 1], out[i + 2] = ox + sw * st_ / ct_, oy * cf_ - oz * sf_, sw / ct_
        # chassis: drag, extra (guidance) wrench, Newton-Euler
        if self._aero > 0.0:
            k = self._aero * math.sqrt(vx * vx + vy * vy + vz * vz)
            Fcx -= k * vx
            Fcy -= k * vy
            Fcz -= k * vz
        if cw is not None:
            Fcx += cw[0]
            Fcy += cw[1]
            Fcz += cw[2]
            Mcx += a00 * cw[3] + a10 * cw[4] + a20 * cw[5]
            Mcy += a01 * cw[3] + a11 * cw[4] + a21 * cw[5]
            Mcz += a02 * cw[3] + a12 * cw[4] + a22 * cw[5]
        m = p.chassis_mass
        out[30], out[31], out[32] = Fcx / m, Fcy / m, Fcz / m
        Ix, Iy, Iz = self._Ich
        out[45] = (Mcx - (wy * Iz * wz - wz * Iy * wy)) / Ix
        out[46] = (Mcy - (wz * Ix * wx - wx * Iz * wz)) / Iy
        out[47] = (Mcz - (wx * Iy * wy - wy * Ix * wx)) / Iz
        sw = wy * sf + wz * cf
        out[15], out[16], out[17] = wx + sw * st / ct, wy * cf - wz * sf, sw / ct
        return np.fromiter(out, float, 69)

    # ------------------------------------------------------------------ outputs
    def spindle_state(self, x, xdot=None):
        """Spindle position, velocity and acceleration of the four wheels.

        Parameters
        ----------
        x : ndarray (n_state,) or (n, n_state)
        xdot : ndarray like x, optional
            State derivative (from :meth:`rhs`); needed for the acceleration.

        Returns
        -------
        pos, vel : ndarray (4, 6) or (4, n, 6)
            [x, y, z, roll, pitch + spin angle, yaw] of each wheel and its time derivative.
        acc : ndarray like pos, or None
            Second time derivative (None without ``xdot``).
        """
        x = self._check_state(x)
        batch = x.ndim == 2
        X = x if batch else x[None, :]
        n = X.shape[0]
        P = X[:, _SL_P].reshape(n, 5, 3)[:, 1:]
        eta = X[:, _SL_ETA].reshape(n, 5, 3)[:, 1:]
        V = X[:, _SL_V].reshape(n, 5, 3)[:, 1:]
        W = X[:, _SL_W].reshape(n, 5, 3)[:, 1:]
        pos = np.empty((n, 4, 6))
        vel = np.empty((n, 4, 6))
        pos[..., :3] = P
        pos[..., 3:] = eta
        pos[..., 4] += X[:, _SL_ALPHA]
        vel[..., :3] = V
        vel[..., 3:] = euler_rates(eta, W)
        vel[..., 4] += X[:, _SL_OMEGA]
        acc = None
        if xdot is not None:
            xd = self._check_state(xdot, "xdot")
            Xd = xd if batch else xd[None, :]
            if Xd.shape != X.shape:
                raise ValueError(f"VehicleModel.spindle_state: 'xdot' shape {xd.shape} differs "
                                 f"from 'x' shape {x.shape}")
            acc = np.empty((n, 4, 6))
            acc[..., :3] = Xd[:, _SL_V].reshape(n, 5, 3)[:, 1:]
            acc[..., 3:] = euler_accelerations(eta, W, Xd[:, _SL_W].reshape(n, 5, 3)[:, 1:])
            acc[..., 4] += Xd[:, _SL_OMEGA]
        out = [np.ascontiguousarray(a.transpose(1, 0, 2)) if a is not None else None
               for a in (pos, vel, acc)]
        if not batch:
            out = [a[:, 0, :] if a is not None else None for a in out]
        return tuple(out)

    def chassis_pose(self, x) -> np.ndarray:
        """Chassis pose [x, y, z, roll, pitch, yaw] (road frame, ZYX), shape (6,) or (n, 6)."""
        x = self._check_state(x)
        return np.concatenate((x[..., 0:3], x[..., 15:18]), axis=-1)

    def energy(self, x) -> float:
        """Mechanical energy [J]: kinetic + gravity + springs, stops, anti-roll bars, bushings.

        Conserved by :meth:`rhs` with zero wrench, no dampers, no drag, no driver (kp = ki = 0).
        """
        x = self._check_state(x)
        P = x[_SL_P].reshape(5, 3)
        eta = x[_SL_ETA].reshape(5, 3)
        V = x[_SL_V].reshape(5, 3)
        W = x[_SL_W].reshape(5, 3)
        Om = x[_SL_OMEGA]
        T = 0.5 * np.sum(self.m * np.sum(V * V, axis=1)) + 0.5 * np.sum(self.I * W * W)
        T += 0.5 * np.sum(self.I_s * (W[1:, 1] + Om) ** 2)
        U = self.g * np.sum(self.m * P[:, 2])
        R = rotation_zyx(eta)
        rho = (P[1:] - P[0]) @ R[0]
        d = rho - self.r0
        dz = d[:, 2]
        db_ = np.maximum(dz - self.s_bump, 0.0)
        dr_ = np.maximum(-dz - self.s_reb, 0.0)
        U += np.sum(self.F0 * dz + 0.5 * self.k_s * dz ** 2
                    + 0.5 * self.k1 * (db_ ** 2 + dr_ ** 2)
                    + 0.25 * self.k3 * (db_ ** 4 + dr_ ** 4))
        U += 0.5 * np.sum(self.k_arb * (dz - dz[_PARTNER]) ** 2) / 2.0   # each bar counted twice
        U += 0.5 * np.sum(self.k_xy * d[:, :2] ** 2)
        Rrel = R[0].T @ R[1:]
        th = 0.5 * np.stack((Rrel[:, 2, 1] - Rrel[:, 1, 2], Rrel[:, 0, 2] - Rrel[:, 2, 0],
                             Rrel[:, 1, 0] - Rrel[:, 0, 1]), axis=1)
        U += 0.5 * np.sum(self.k_rot * th ** 2)
        return float(T + U)

    # ------------------------------------------------------------------ equilibrium
    def static_wheel_loads(self) -> np.ndarray:
        """Spindle loads (4, 6) of the static equilibrium on level ground.

        Vertical only: Fz_j = m_s g (b/L or a/L) / 2 + m_u,j g (left/right symmetric share; the
        four-support warp indeterminacy is resolved by symmetry).  Sum of Fz = total weight.
        """
        p = self.params
        a, L = p.cg_to_front_axle, p.wheelbase
        share = np.array([(L - a) / L, (L - a) / L, a / L, a / L]) / 2.0
        out = np.zeros((4, 6))
        out[:, 2] = self.g * (p.chassis_mass * share + self.m_u)
        return out

    def _design_state(self, speed):
        x = np.zeros(self.n_state)
        P = np.zeros((5, 3))
        P[0, 2] = self.params.cg_height
        P[1:] = P[0] + self.r0
        x[_SL_P] = P.ravel()
        V = np.zeros((5, 3))
        V[:, 0] = speed
        x[_SL_V] = V.ravel()
        x[_SL_OMEGA] = speed / self.R_w
        return x

    def initial_state(self, speed, wheel_loads=None) -> np.ndarray:
        """Equilibrium state driving straight along +x at ``speed``.

        The chassis CG starts above the road origin (x = y = yaw = 0), all bodies move with
        ``speed`` along x, the wheels roll (spin rate speed / wheel_radius), nothing rotates.
        The chassis is level (roll = pitch = 0) with the mean wheel-centre height at its design
        value (the mean wheel radius: system A has no tires, so the height of the whole car is
        free); the chassis height and the 6 relative coordinates of each carrier are solved
        (Levenberg-Marquardt) so that every carrier is at rest relative to the chassis under
        ``wheel_loads`` (its acceleration equals that of the chassis point it sits at).  For
        balanced loads (the default static loads) this is the static equilibrium: all
        accelerations vanish.  For other loads (e.g. a measured first sample) the chassis starts
        with the acceleration the load imbalance implies.  The driver integrator is set so that
        the drive torque balances the rear wheels' spindle torque about y when ``wheel_loads`` are
        given (the equilibrium is solved with that torque); with the default static loads the
        integrator starts at 0 (the equilibrium is solved with zero drive torque) and the driver
        acts on the speed error from t = 0 on.

        Parameters
        ----------
        speed : float
            Forward speed [m/s].
        wheel_loads : ndarray (4, 6), optional
            Spindle loads to be in equilibrium with; default :meth:`static_wheel_loads`.

        Returns
        -------
        x0 : ndarray (n_state,)
        """
        from scipy.optimize import least_squares

        try:
            speed = float(speed)
        except (TypeError, ValueError):
            raise ValueError(f"initial_state: 'speed' must be a number, got {speed!r}") from None
        if not math.isfinite(speed):
            raise ValueError(f"initial_state: 'speed' must be finite, got {speed!r}")
        static = wheel_loads is None
        if static:
            wl = self.static_wheel_loads()
        else:
            wl = np.asarray(wheel_loads, dtype=float)
            if wl.shape != (4, 6):
                raise ValueError(f"initial_state: 'wheel_loads' must have shape (4, 6), "
                                 f"got {wl.shape}")
            if not np.all(np.isfinite(wl)):
                i = np.argwhere(~np.isfinite(wl))[0]
                raise ValueError(f"initial_state: 'wheel_loads' not finite at index {tuple(i)}")
        base = self._design_state(speed)
        base[_I_ZI] = 1.0                 # with _DriverOverride: drive torque = T_need
        p = self.params
        # driver: the equilibrium is solved with the drive torque T_need that balances the rear
        # wheels' spindle torque about y (0 for static loads); for given loads the integrator is
        # set so that kp e + ki zi = T_need (zi = 0 without integral action)
        T_need = 0.0 if static else -float(wl[2, 4] + wl[3, 4])
        T_need = min(max(T_need, -p.torque_limit), p.torque_limit)
        e = self.target_speed - speed
        # static loads: integrator 0, the driver acts on the speed error from t = 0 on
        zi0 = (T_need - p.kp * e) / p.ki if (p.ki > 0.0 and not static) else 0.0

        def build(q):
            x = base.copy()
            eta = np.zeros((5, 3))
            eta[0, :2] = q[1:3]
            eta[1:] = eta[0] + q[15:27].reshape(4, 3)
            R0 = rotation_zyx(eta[0])
            P = np.zeros((5, 3))
            P[0, 2] = p.cg_height + q[0]
            P[1:] = P[0] + (self.r0 + q[3:15].reshape(4, 3)) @ R0.T
            x[_SL_P] = P.ravel()
            x[_SL_ETA] = eta.ravel()
            return x

        def resid(qc):
            q = np.concatenate(([qc[0], 0.0, 0.0], qc[1:]))
            x = build(q)
            xd = self.rhs(0.0, x, wl)
            A = xd[_SL_V].reshape(5, 3)
            Wd = xd[_SL_W].reshape(5, 3)
            # carriers at rest relative to the chassis: their accelerations equal those of the
            # chassis points they sit at (a_cg + alpha x r; nothing rotates), same angular accel.
            r = x[3:15].reshape(4, 3) - x[0:3]
            al = Wd[0]                                      # chassis level: body = road axes
            a_pt = A[0] + np.stack((al[1] * r[:, 2] - al[2] * r[:, 1],
                                    al[2] * r[:, 0] - al[0] * r[:, 2],
                                    al[0] * r[:, 1] - al[1] * r[:, 0]), axis=1)
            # without tires the height of the whole car is free: fix the mean wheel-centre
            # height to its design value (residual scaled 100 (m/s^2)/m)
            zc = x[5:15:3].mean() - self._z_wc_design
            return np.concatenate(([100.0 * zc], (A[1:] - a_pt).ravel(),
                                   (Wd[1:] - Wd[0]).ravel()))

        saved = (self.target_speed, p)
        try:   # solve with the torque T_need: target = speed, zi = T_need / ki
            self.target_speed = speed
            self.params = _DriverOverride(p, T_need)
            sol = least_squares(resid, np.zeros(25), method="lm", xtol=1e-15, ftol=1e-15,
                                gtol=1e-15, max_nfev=2000)
        finally:
            self.target_speed, self.params = saved
        x0 = build(np.concatenate(([sol.x[0], 0.0, 0.0], sol.x[1:])))
        x0[_I_ZI] = zi0
        return x0


class _DriverOverride:
    """Parameter proxy whose driver outputs the constant torque T (kp = 0, ki zi = T, zi = 1)."""

    def __init__(self, p, T):
        self._p = p
        self.kp = 0.0
        self.ki = T
        self.torque_limit = abs(T) + 1.0

    def __getattr__(self, name):
        return getattr(self._p, name)


def rk4_step(f, t: float, x: np.ndarray, h: float) -> np.ndarray:
    """One classical Runge-Kutta step (order 4) of x' = f(t, x)."""
    k1 = f(t, x)
    k2 = f(t + 0.5 * h, x + 0.5 * h * k1)
    k3 = f(t + 0.5 * h, x + 0.5 * h * k2)
    k4 = f(t + h, x + h * k3)
    return x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def integrate_fixed(model: VehicleModel, t0: float, x0, h: float, n_steps: int, wrench_fn):
    """Fixed-step classical RK4 integration of system A with a state-dependent spindle load.

    RK4 is adequate: the fastest modes of the reference vehicle on 220 kN/m tires (bushings,
    up to ~64 Hz, |lambda| ~ 400 1/s, from the linearised model) satisfy |lambda h| < 2.8 (RK4
    stability bound on the imaginary / real axis) for h <= 1 ms; stiffer tires are the
    caller's to check.

    Parameters
    ----------
    model : VehicleModel
    t0 : float
        Start time [s].
    x0 : ndarray (n_state,)
    h : float
        Step [s], > 0.
    n_steps : int
        Number of steps, >= 0.
    wrench_fn : callable
        ``wrench_fn(t, x) -> (4, 6)`` spindle loads (e.g. a tire model coupled to the spindles).

    Returns
    -------
    t : ndarray (n_steps + 1,)
    X : ndarray (n_steps + 1, n_state)
    """
    if not (isinstance(h, (int, float)) and math.isfinite(h) and h > 0):
        raise ValueError(f"integrate_fixed: 'h' must be a finite number > 0, got {h!r}")
    if isinstance(n_steps, bool) or not isinstance(n_steps, (int, np.integer)) or n_steps < 0:
        raise ValueError(f"integrate_fixed: 'n_steps' must be an integer >= 0, got {n_steps!r}")
    x = model._check_state(x0, "x0").copy()
    if x.ndim != 1:
        raise ValueError(f"integrate_fixed: 'x0' must have shape ({model.n_state},), got {x.shape}")

    def f(t, x):
        return model.rhs(t, x, wrench_fn(t, x))

    t = t0 + h * np.arange(n_steps + 1)
    X = np.empty((n_steps + 1, model.n_state))
    X[0] = x
    for k in range(n_steps):
        x = rk4_step(f, t[k], x, h)
        X[k + 1] = x
    return t, X
