"""Analytic, smooth and invertible motion of a thick-walled prolate LV.

Reference (ED) geometry: in a local frame (origin at the center of the
spheroids, ``z`` along the long axis toward the base) the wall lies between two
confocal prolate spheroids with focal distance ``d``,

    x = d sinh(lam) sin(mu) cos(th),  y = d sinh(lam) sin(mu) sin(th),
    z = -d cosh(lam) cos(mu),

``lam_endo <= lam <= lam_epi`` (``mu = 0`` is the apex), truncated by the base
plane ``z = z_base``.  Write ``u = cosh(lam)`` and ``C = cos(mu)^2``.

Motion at time ``t`` with activation ``s(t)`` (0 at ED, 1 at ES) is the
composition of

1. a transmural map ``u -> U`` at fixed ``(mu, th)``, defined by
   ``V(U) - V(U_endo) = (kappa / c) (V(u) - V(u_endo))`` with
   ``V(w) = w^3/3 - C w``: the endocardium moves to
   ``U_endo = cosh(lam_endo - s delta a)`` (circumferential shortening) and the
   wall thickens so that every shell keeps the volume fraction ``kappa / c``;
2. a rotation about the long axis by an angle linear in ``1 - cos(mu)`` from
   apex to base (twist);
3. longitudinal scaling by ``c(t)`` about the fixed epicardial apex (the base
   descends toward the apex).

``a(mu, th)`` is 1 in normal myocardium and ``1 - severity`` in an infarct
core.  Because ``V'(u) du`` is the prolate volume element, step 1 has Jacobian
``kappa / c``, step 2 has 1 and step 3 has ``c``: ``det F = kappa =
1 - s volume_change a`` exactly, i.e. in ``[1 - volume_change, 1]``.  Every step
has a closed-form inverse except step 1, a monotone cubic solved by Newton
iterations to machine precision.  All steps are complex-analytic, so the
deformation gradient is computed by complex-step differentiation (exact to
rounding).  The map is defined on the myocardium and outside it
(``lam >= lam_endo``); cavity points map to NaN.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..errors import InputError, ParameterError
from .parameters import PhantomParameters, _unit

if TYPE_CHECKING:
    import pyvista as pv

__all__ = ["LVMotion", "activation_curve"]

LPS_ANTERIOR = np.array([0.0, -1.0, 0.0])


def activation_curve(t: np.ndarray, params: PhantomParameters) -> np.ndarray:
    """Activation ``s(t)`` in [0, 1]: 0 at ED, 1 at ES (C1 smooth).

    Raised-cosine contraction over ``systole_fraction`` of the R-R interval,
    raised-cosine relaxation over ``relaxation_fraction``, then rest.
    """
    t = np.asarray(t, float) % params.cycle_length
    ts = params.systole_fraction * params.cycle_length
    tr = params.relaxation_fraction * params.cycle_length
    up = 0.5 * (1 - np.cos(np.pi * np.clip(t / ts, 0, 1)))
    down = 0.5 * (1 + np.cos(np.pi * np.clip((t - ts) / tr, 0, 1)))
    return np.where(t <= ts, up, down)


def _smoothstep(x):
    """C2 smoothstep 6x^5 - 15x^4 + 10x^3 clipped to [0, 1] (complex-step safe)."""
    xr = np.real(x)
    poly = x * x * x * (x * (6 * x - 15) + 10)
    return np.where(xr <= 0, 0.0, np.where(xr >= 1, 1.0, poly))


def _cubic_V(w, C):
    return w * w * w / 3 - C * w


def _solve_V(R, C, w):
    """Largest root ``w >= 1`` of ``w^3/3 - C w = R`` by Newton from guess ``w``."""
    for _ in range(60):
        step = (_cubic_V(w, C) - R) / (w * w - C)
        w = w - step
        if np.all(np.abs(step) <= 1e-15 * np.abs(w)):
            break
    return w


@dataclass(frozen=True)
class _State:
    s: float  # activation
    c: float  # longitudinal scale
    delta: float  # endocardial lam decrease (normal myocardium)
    vc: float  # volume change
    rot_apex: float  # rotation about +z at the apex, rad
    rot_base: float  # rotation about +z at the mid-wall base, rad
    z_pole: float  # z of the epicardial apex after step 1, mm


class LVMotion:
    """Analytic ground-truth LV motion over one cardiac cycle.

    Parameters
    ----------
    params : PhantomParameters
        Geometry, orientation, motion and timing.

    Attributes
    ----------
    frame_times : ndarray of shape (F,)
        Frame times, s (frame 0 = ED).
    apex, base_center : ndarray of shape (3,)
        ED epicardial apex and center of the base plane, mm LPS.
    long_axis : ndarray of shape (3,)
        Unit vector apex -> base.
    rotation : ndarray of shape (3, 3)
        Columns: local x (toward the anterior RV insertion), y, z (long axis).
    origin : ndarray of shape (3,)
        Center of the prolate spheroids, mm LPS.
    """

    def __init__(self, params: PhantomParameters) -> None:
        p = params
        self.params = p
        self.d = p.focal_length
        self.u_epi = p.apex_semi_axis / self.d
        self.u_endo = np.hypot(p.endo_radius, self.d) / self.d
        self.lam_endo = float(np.arccosh(self.u_endo))
        self.u_mid = float(np.cosh(0.5 * (self.lam_endo + np.arccosh(self.u_epi))))
        self.z_apex = -p.apex_semi_axis
        self.z_base = p.long_axis_length - p.apex_semi_axis
        ez = _unit(p.long_axis, "PhantomParameters.long_axis")
        ant = LPS_ANTERIOR - (LPS_ANTERIOR @ ez) * ez
        if np.linalg.norm(ant) < 0.1:
            raise ParameterError("PhantomParameters.long_axis must not be antero-posterior")
        ant /= np.linalg.norm(ant)
        t = np.deg2rad(p.rv_insertion_deg)  # toward the septum = right-handed about -z
        ex = ant * np.cos(t) + np.cross(-ez, ant) * np.sin(t)
        self.rotation = np.column_stack([ex, np.cross(ez, ex), ez])
        self.long_axis = ez
        center_z = 0.5 * (self.z_apex + self.z_base)
        self.origin = np.asarray(p.heart_center, float) - center_z * ez
        self.apex = self.origin + self.z_apex * ez
        self.base_center = self.origin + self.z_base * ez
        self.frame_times = p.frame_times
        # twist reference: mid-wall base ring
        self._cos_mu_ref = -self.z_base / (self.d * self.u_mid)
        i0 = np.deg2rad(p.infarct_center_deg)  # positive = toward the free wall
        self._infarct_dir = (np.cos(i0), np.sin(i0))
        self._states = [self._state(float(s)) for s in activation_curve(self.frame_times, p)]

    # ----------------------------------------------------------- internals
    def _state(self, s: float) -> _State:
        p = self.params
        sinh_e = np.sqrt(self.u_endo**2 - 1) * (1 - p.endo_shortening)
        delta = self.lam_endo - np.arcsinh(sinh_e)
        c = 1 - s * p.longitudinal_shortening
        kappa = 1 - s * p.volume_change
        ue = np.cosh(self.lam_endo - s * delta)
        R = _cubic_V(ue, 1.0) + kappa / c * (_cubic_V(self.u_epi, 1.0) - _cubic_V(self.u_endo, 1.0))
        upole = float(_solve_V(np.array(R), 1.0, np.array(self.u_epi)))
        return _State(
            s=s,
            c=c,
            delta=s * delta,
            vc=s * p.volume_change,
            rot_apex=-s * np.deg2rad(p.apex_rotation_deg),
            rot_base=-s * np.deg2rad(p.base_rotation_deg),
            z_pole=-self.d * upole,
        )

    def _frame_state(self, frame: int) -> _State:
        if not isinstance(frame, int | np.integer) or not 0 <= frame < len(self._states):
            raise InputError(f"frame must be an integer in [0, {len(self._states)}), got {frame!r}")
        return self._states[int(frame)]

    def _prolate(self, x, y, z):
        rho2 = x * x + y * y
        r1 = np.sqrt(rho2 + (z - self.d) ** 2)
        r2 = np.sqrt(rho2 + (z + self.d) ** 2)
        u = (r1 + r2) / (2 * self.d)
        return u, -z / (self.d * u)

    def _angle(self, cm, st: _State):
        frac = (1 - cm) / (1 - self._cos_mu_ref)
        return st.rot_apex + (st.rot_base - st.rot_apex) * frac

    def _weight(self, cm, x, y):
        """Infarct weight ``a`` (1 normal, ``1 - severity`` in the core) at reference angle."""
        p = self.params
        if not p.infarct:
            return 1.0
        zeta = (-self.d * self.u_mid * cm - self.z_apex) / p.long_axis_length
        b = p.infarct_border
        w_long = _smoothstep((zeta - p.infarct_lower + b / 2) / b) * _smoothstep(
            (p.infarct_upper + b / 2 - zeta) / b
        )
        rho2 = x * x + y * y
        on_axis = np.real(rho2) < 1e-20
        rho = np.sqrt(np.where(on_axis, 1.0, rho2))
        cos_d = np.where(on_axis, 1.0, (x * self._infarct_dir[0] + y * self._infarct_dir[1]) / rho)
        hw, bw = np.deg2rad(p.infarct_halfwidth_deg), np.deg2rad(p.infarct_border_deg)
        lo, hi = np.cos(hw + bw / 2), np.cos(hw - bw / 2)
        w_ang = _smoothstep((cos_d - lo) / (hi - lo))
        return 1 - p.infarct_severity * w_long * w_ang

    def _endo(self, a, st: _State):
        return np.cosh(self.lam_endo - st.delta * a), 1 - st.vc * a

    def _forward_local(self, q, st: _State):
        x, y, z = q[..., 0], q[..., 1], q[..., 2]
        u, cm = self._prolate(x, y, z)
        C = cm * cm
        ue, kappa = self._endo(self._weight(cm, x, y), st)
        R = _cubic_V(ue, C) + kappa / st.c * (_cubic_V(u, C) - _cubic_V(self.u_endo, C))
        U = _solve_V(R, C, u * ue / self.u_endo)
        k = np.sqrt(U * U - 1) / np.sqrt(u * u - 1)
        phi = self._angle(cm, st)
        cp, sp = np.cos(phi), np.sin(phi)
        z1 = -self.d * U * cm
        out = np.stack(
            [k * (x * cp - y * sp), k * (x * sp + y * cp), self.z_apex + st.c * (z1 - st.z_pole)],
            axis=-1,
        )
        return np.where((np.real(u) < self.u_endo - 1e-12)[..., None], np.nan, out)

    def _inverse_local(self, p, st: _State):
        """Reference local coordinates, plus current ``U`` and ``U_endo``."""
        x2, y2 = p[..., 0], p[..., 1]
        z1 = st.z_pole + (p[..., 2] - self.z_apex) / st.c
        U, cm = self._prolate(x2, y2, z1)
        C = cm * cm
        phi = self._angle(cm, st)
        cp, sp = np.cos(phi), np.sin(phi)
        x1, y1 = x2 * cp + y2 * sp, -x2 * sp + y2 * cp
        ue, kappa = self._endo(self._weight(cm, x1, y1), st)
        Uc = np.maximum(U, ue)  # cavity points are masked below
        R = _cubic_V(self.u_endo, C) + st.c / kappa * (_cubic_V(Uc, C) - _cubic_V(ue, C))
        u = _solve_V(R, C, Uc * self.u_endo / ue)
        k = np.sqrt(u * u - 1) / np.sqrt(Uc * Uc - 1)
        q = np.stack([k * x1, k * y1, -self.d * u * cm], axis=-1)
        return q, U, ue

    def to_local(self, X: np.ndarray) -> np.ndarray:
        """LPS points ``(..., 3)`` to local coordinates (origin, long axis = z), mm."""
        return (np.asarray(X, float) - self.origin) @ self.rotation

    def to_lps(self, q: np.ndarray) -> np.ndarray:
        """Local coordinates ``(..., 3)`` to LPS points, mm."""
        return q @ self.rotation.T + self.origin

    # -------------------------------------------------------------- public
    def forward(self, X: np.ndarray, frame: int) -> np.ndarray:
        """Current position ``x = phi_t(X)`` of reference points.

        Parameters
        ----------
        X : ndarray of shape (..., 3)
            ED positions, mm LPS (myocardium or outside it).
        frame : int
            Frame index.

        Returns
        -------
        x : ndarray of shape (..., 3)
            Positions at ``frame``, mm LPS; NaN for cavity points.
        """
        return self.to_lps(self._forward_local(self.to_local(X), self._frame_state(frame)))

    def inverse(self, x: np.ndarray, frame: int) -> np.ndarray:
        """Reference position ``X = phi_t^{-1}(x)``; NaN for points in the current cavity."""
        st = self._frame_state(frame)
        q, U, ue = self._inverse_local(self.to_local(x), st)
        q = np.where((U < ue - 1e-12)[..., None], np.nan, q)
        return self.to_lps(q)

    def displacement(self, X: np.ndarray, frame: int) -> np.ndarray:
        """``phi_t(X) - X``, ndarray of shape (..., 3), mm."""
        return self.forward(X, frame) - np.asarray(X, float)

    def trajectories(self, X: np.ndarray) -> np.ndarray:
        """Positions of reference points ``(n, 3)`` at every frame, ``(F, n, 3)``, mm."""
        return np.stack([self.forward(X, f) for f in range(len(self.frame_times))])

    def deformation_gradient(self, X: np.ndarray, frame: int) -> np.ndarray:
        """Deformation gradient ``dx/dX`` (LPS), ndarray of shape (..., 3, 3).

        Complex-step derivative of the analytic map (exact to rounding).
        """
        st = self._frame_state(frame)
        q = self.to_local(X).astype(complex)
        h = 1e-30
        cols = []
        for k in range(3):
            qk = q.copy()
            qk[..., k] += 1j * h
            cols.append(np.imag(self._forward_local(qk, st)) / h)
        F_local = np.stack(cols, axis=-1)
        return self.rotation @ F_local @ self.rotation.T

    def cardiac_frame(self, X: np.ndarray) -> np.ndarray:
        """Columns radial, circumferential, longitudinal at reference points, (..., 3, 3).

        Radial is outward perpendicular to the long axis, longitudinal along the
        long axis toward the base, circumferential = longitudinal x radial.
        """
        rel = np.asarray(X, float) - self.origin
        radial = rel - (rel @ self.long_axis)[..., None] * self.long_axis
        norm = np.linalg.norm(radial, axis=-1, keepdims=True)
        radial = np.where(norm > 1e-12, radial / np.maximum(norm, 1e-300), self.rotation[:, 0])
        longi = np.broadcast_to(self.long_axis, radial.shape)
        return np.stack([radial, np.cross(longi, radial), longi], axis=-1)

    def strain(self, X: np.ndarray, frame: int) -> np.ndarray:
        """Green-Lagrange strain wrt ED in the cardiac frame, (..., 6) = Err Ecc Ell Erc Erl Ecl."""
        F = self.deformation_gradient(X, frame)
        E = 0.5 * (np.swapaxes(F, -1, -2) @ F - np.eye(3))
        Q = self.cardiac_frame(X)
        Ec = np.swapaxes(Q, -1, -2) @ E @ Q
        idx = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))
        return np.stack([Ec[..., i, j] for i, j in idx], axis=-1)

    def contractility(self, X: np.ndarray) -> np.ndarray:
        """Fraction of normal active contraction at reference points, (...,): 1 normal."""
        q = self.to_local(X)
        _, cm = self._prolate(q[..., 0], q[..., 1], q[..., 2])
        return np.broadcast_to(self._weight(cm, q[..., 0], q[..., 1]), cm.shape).astype(float)

    def wall_coordinates(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Transmural ``w`` (0 endo, 1 epi), axial ``zeta`` (0 apex, 1 base) and angle (deg).

        The angle is measured about the long axis from the anterior RV
        insertion toward the free wall (AHA sector direction), in [0, 360).
        """
        q = self.to_local(X)
        u, _ = self._prolate(q[..., 0], q[..., 1], q[..., 2])
        w = (np.arccosh(u) - self.lam_endo) / (np.arccosh(self.u_epi) - self.lam_endo)
        zeta = (q[..., 2] - self.z_apex) / self.params.long_axis_length
        ang = np.rad2deg(np.arctan2(q[..., 1], q[..., 0])) % 360.0
        return w, zeta, ang

    def inside_myocardium(self, X: np.ndarray) -> np.ndarray:
        """Whether ED points ``(..., 3)`` lie in the myocardium, bool (...)."""
        q = self.to_local(X)
        u, _ = self._prolate(q[..., 0], q[..., 1], q[..., 2])
        return (u >= self.u_endo) & (u <= self.u_epi) & (q[..., 2] <= self.z_base)

    def inside_cavity(self, X: np.ndarray) -> np.ndarray:
        """Whether ED points ``(..., 3)`` lie in the blood pool, bool (...)."""
        q = self.to_local(X)
        u, _ = self._prolate(q[..., 0], q[..., 1], q[..., 2])
        return (u < self.u_endo) & (q[..., 2] <= self.z_base)

    def _surface(self, u: float, n_theta: int = 72, n_mu: int = 40) -> pv.PolyData:
        import pyvista as pv

        cmb = -self.z_base / (self.d * u)
        mus = np.linspace(0, np.arccos(cmb), n_mu + 1)[1:]
        th = np.linspace(0, 2 * np.pi, n_theta, endpoint=False)
        M, T = np.meshgrid(mus, th, indexing="ij")
        sh = np.sqrt(u * u - 1)
        ring = np.stack(
            [
                self.d * sh * np.sin(M) * np.cos(T),
                self.d * sh * np.sin(M) * np.sin(T),
                -self.d * u * np.cos(M),
            ],
            axis=-1,
        ).reshape(-1, 3)
        pts = np.vstack([[0.0, 0.0, -self.d * u], ring])
        j = np.arange(n_theta)
        jn = (j + 1) % n_theta
        faces = [np.column_stack([np.zeros(n_theta, int), 1 + j, 1 + jn])]
        for i in range(n_mu - 1):
            a, b = 1 + i * n_theta + j, 1 + i * n_theta + jn
            faces += [
                np.column_stack([a, a + n_theta, b]),
                np.column_stack([b, a + n_theta, b + n_theta]),
            ]
        tri = np.vstack(faces)
        cells = np.column_stack([np.full(len(tri), 3), tri]).ravel()
        return pv.PolyData(self.to_lps(pts), cells)

    @property
    def endo_surface(self) -> pv.PolyData:
        """ED endocardial surface (triangles, open at the base), mm LPS."""
        return self._surface(self.u_endo)

    @property
    def epi_surface(self) -> pv.PolyData:
        """ED epicardial surface (triangles, open at the base), mm LPS."""
        return self._surface(self.u_epi)

    def sample_myocardium(self, spacing: float = 0.3) -> np.ndarray:
        """ED myocardial points on a regular grid of the local frame, ``(n, 3)`` mm LPS.

        The grid has ``spacing`` mm and is shifted by a quarter spacing so that no
        point lies on the long axis (where the radial direction is undefined).
        """
        if not spacing > 0:
            raise InputError(f"spacing must be positive (mm), got {spacing}")
        r = self.params.epi_radius
        ax = np.arange(-r, r + 1e-9, spacing) + spacing / 4
        az = np.arange(self.z_apex, self.z_base + 1e-9, spacing) + spacing / 4
        q = np.stack(np.meshgrid(ax, ax, az, indexing="ij"), axis=-1).reshape(-1, 3)
        X = self.to_lps(q)
        return X[self.inside_myocardium(X)]
