#!/usr/bin/env python3
"""Independent peer implementation of the roller ride model (MODEL.md), travel scenario.

11-DOF ride model (seat, cab, rear frame, front frame, drum), rubber / hydraulic /
pneumatic cab mounts, Bekker soil under the two drum halves (MODEL.md 4.7) and the
two rear tyres (4.6, massless contact node in series with the tyre), measured
terrain profile with the start-up ramp, static equilibrium by Newton, classical
RK4 at the scenario tick.  Written from MODEL.md, the paper and the rig TOML files
only.  See NOTES.md for every interpretation made.
"""
import argparse
import math
import sys
import time
import tomllib

import numpy as np

GL_N = 12
# Switches for ablation experiments only (ablate.py); the model of MODEL.md is the default.
RULES = {"clamp_j": True}
GL_XI, GL_W = np.polynomial.legendre.leggauss(GL_N)

NDOF = 11
# indices of generalised coordinates
ZS, ZC, PC, TC, ZRF, PRF, TRF, ZFF, TFF, ZD, TD = range(NDOF)


def val(tbl, key, unit=None):
    e = tbl[key]
    if isinstance(e, dict):
        if unit is not None and e.get("unit") != unit:
            raise ValueError(f"{key}: unit {e.get('unit')!r}, expected {unit!r}")
        return float(e["value"])
    return e


class Terrain:
    """Measured profile CSV s_m,left_m,right_m (uniform grid).

    left_m = side 2 (y = +b7), right_m = side 1 (y = -b6).  Linear interpolation in s.
    Table rows: 0 = drum half 1 (y=-B_d/4), 1 = drum half 2 (y=+B_d/4),
    2 = side 1 track (tyre 1), 3 = side 2 track (tyre 2).
    """

    def __init__(self, path, y_side1, y_side2, y_halves):
        with open(path) as f:
            header = f.readline().strip().split(",")
        if header != ["s_m", "left_m", "right_m"]:
            raise ValueError(f"terrain header {header}")
        data = np.loadtxt(path, delimiter=",", skiprows=1)
        s = data[:, 0]
        self.s0 = s[0]
        self.n = len(s)
        self.h = (s[-1] - s[0]) / (self.n - 1)
        if np.max(np.abs(np.diff(s) - self.h)) > 1e-6 * self.h + 1e-9:
            raise ValueError("terrain grid is not uniform")
        side2 = data[:, 1]
        side1 = data[:, 2]
        # a drum half at y reads the linear interpolation across the two tracks
        rows = []
        for y in y_halves:
            w2 = (y - y_side1) / (y_side2 - y_side1)
            rows.append((1.0 - w2) * side1 + w2 * side2)
        rows.append(side1)
        rows.append(side2)
        self.tab = np.array(rows)
        self.smax = s[-1]

    def lookup(self, rows, pos):
        """rows: int array (k,), pos: array (k, m) of s positions -> q (k, m)."""
        u = (pos - self.s0) / self.h
        i = np.floor(u).astype(np.int64)
        if i.min() < 0 or i.max() >= self.n - 1:
            raise ValueError("terrain position outside the profile")
        f = u - i
        r = rows[:, None]
        q0 = self.tab[r, i]
        q1 = self.tab[r, i + 1]
        return q0 + f * (q1 - q0)


class Model:
    def __init__(self, rig, scen, mount, terrain_path):
        g = rig
        self.g = val(g["gravity"], "g", "m/s^2")
        M = g["masses"]; I = g["inertias"]; L = g["lengths"]
        m_s, m_c, m_ff, m_rf, m_d = (val(M, k, "kg") for k in ("m_s", "m_c", "m_ff", "m_rf", "m_d"))
        i_cx, i_cy, i_rfx, i_rfy, i_ffx, i_dx = (val(I, k, "kg*m^2") for k in
                                                  ("i_cx", "i_cy", "i_rfx", "i_rfy", "i_ffx", "i_dx"))
        b = {k: val(L, k, "m") for k in L}
        self.b1, b2, b3, b4, b5, b6, b7 = (b[k] for k in ("b1", "b2", "b3", "b4", "b5", "b6", "b7"))
        self.l1, l2, l3, l4, l5, l6, l7, l8 = (b[k] for k in ("l1", "l2", "l3", "l4", "l5", "l6", "l7", "l8"))
        self.mass = np.array([m_s, m_c, i_cy, i_cx, m_rf, i_rfy, i_rfx, m_ff, i_ffx, m_d, i_dx])
        self.grav = np.zeros(NDOF)
        for k, m in ((ZS, m_s), (ZC, m_c), (ZRF, m_rf), (ZFF, m_ff), (ZD, m_d)):
            self.grav[k] = m * self.g
        self.weight = float(sum(self.grav))
        # geometry (MODEL.md 2)
        self.xc = np.array([-l2, -l2, +l3, +l3])
        self.yc = np.array([-b2, +b3, -b2, +b3])
        self.xr = np.array([-l5, -l5, -l4, -l4])
        self.xt = +l7
        self.yt = np.array([-b6, +b7])
        self.xa = -(l6 + l8)
        self.yd = np.array([-b4, +b5])
        self.wheelbase = l6 + l8 + l7
        # elements
        self.k_s = val(g["seat"], "k_s", "N/m"); self.c_s = val(g["seat"], "c_s", "N*s/m")
        self.k_d = val(g["drum_mounts"], "k_d", "N/m"); self.c_d = val(g["drum_mounts"], "c_d", "N*s/m")
        T = g["tyres"]
        self.k_t = val(T, "k_t", "N/m"); self.c_t = val(T, "c_t", "N*s/m")
        self.r_t = val(T, "radius", "m"); self.B_t = val(T, "width", "m"); self.slip_t = val(T, "slip", "1")
        D = g["drum"]
        self.r_d = val(D, "radius", "m"); self.B_d = val(D, "width", "m"); self.slip_d = val(D, "slip", "1")
        self.ys = np.array([-self.B_d / 4, +self.B_d / 4])
        A = g["articulation"]
        self.k_a = val(A, "k_a", "N/m"); self.c_a = val(A, "c_a", "N*s/m")
        cm = g["cab_mounts"]
        def per_mount(key, unit):
            f, r = val(cm["front"], key, unit), val(cm["rear"], key, unit)
            return np.array([f, f, r, r])
        self.k_r = per_mount("k_r", "N/m"); self.c_r = per_mount("c_r", "N*s/m")
        self.c_f = per_mount("c_f", "N*s^2/m^2")
        self.k_e = per_mount("k_e", "N/m"); self.k_v = per_mount("k_v", "N/m")
        self.m_air = per_mount("m_air", "kg"); self.c_beta = per_mount("c_beta", "N*s^2/m^2")
        self.mount = mount
        self.Kshear = val(g["bekker"], "shear_modulus", "m")
        # soils
        sc = scen
        S = sc["scenario"]
        self.v0 = val(S, "speed", "m/s")
        self.tick = val(S, "tick", "s")
        self.substeps = int(S["substeps"])
        self.s_offset = val(S, "s_offset", "m")
        self.t_ramp = val(S, "ramp", "s")
        G = sc["ground"]
        if G["drum"] != "bekker":
            raise SystemExit("only the Bekker (travel) drum is implemented in this peer")
        ex = sc.get("exciter", {}).get("preset", "off")
        if ex != "off":
            raise SystemExit("exciter must be off (travel only)")
        def soil(name):
            so = g["bekker_soils"][name]
            return dict(n=val(so, "n", "1"), k_c=val(so, "k_c", "N/m^(n+1)"),
                        k_phi=val(so, "k_phi", "N/m^(n+2)"), c=val(so, "c", "Pa"),
                        tanphi=math.tan(math.radians(val(so, "phi", "deg"))))
        self.soil_d = soil(G["drum_soil"])
        self.soil_t = soil(G["tyre_soil"])
        # terrain
        self.terrain = Terrain(terrain_path, -b6, +b7, self.ys) if terrain_path else None
        self.rows_d = np.array([0, 1]); self.rows_t = np.array([2, 3])
        # state layout: q(11), qd(11), [w(4), wd(4)], zg(2)
        self.pneu = (mount == "pneumatic")
        self.iw = 2 * NDOF
        self.izg = 2 * NDOF + (8 if self.pneu else 0)
        self.nstate = self.izg + 2

    # ------------------------------------------------------------ terrain
    def ramp(self, t):
        if t >= self.t_ramp:
            return 1.0
        return 0.5 * (1.0 - math.cos(math.pi * t / self.t_ramp))

    def q_of(self, rows, pos, r):
        if r == 0.0 or self.terrain is None:
            return np.zeros(pos.shape)
        return r * self.terrain.lookup(rows, pos)

    # ------------------------------------------------------------ soil
    def drum_forces(self, Z, s, r):
        """MODEL.md 4.7 for both halves. Z: (2,) bottom depth of each half."""
        so = self.soil_d; rd = self.r_d
        q0 = self.q_of(self.rows_d, np.full((2, 1), s), r)[:, 0]
        shat = np.clip(Z + q0, 0.0, rd)
        l0 = np.sqrt(rd * rd - (rd - shat) ** 2)
        xend = np.minimum(1.15 * l0, 0.999 * rd)
        half = 0.5 * xend
        x = half[:, None] * (GL_XI[None, :] + 1.0)          # (2,12) nodes on [0, xend]
        w = half[:, None] * GL_W[None, :]
        qx = self.q_of(self.rows_d, s + x, r)
        zx = Z[:, None] + qx - (rd - np.sqrt(rd * rd - x * x))
        pos = zx > 0.0
        zp = np.where(pos, zx, 0.0)
        bb = np.minimum(0.5 * self.B_d, l0)
        kc_b = np.divide(so["k_c"], bb, out=np.zeros_like(bb), where=bb > 0)
        p = (kc_b + so["k_phi"])[:, None] * zp ** so["n"]
        jj = rd * self.slip_d * (np.arcsin(l0 / rd)[:, None] - np.arcsin(x / rd))
        if RULES["clamp_j"]:
            jj = np.maximum(0.0, jj)
        tau = np.where(pos, (so["c"] + p * so["tanphi"]) * (1.0 - np.exp(-jj / self.Kshear)), 0.0)
        integrand = p + tau * x / np.sqrt(rd * rd - x * x)
        F = 0.5 * self.B_d * np.sum(w * integrand, axis=1)
        return F

    def tyre_forces(self, zg, delta, s_t, r):
        """MODEL.md 4.6 for both tyres; zg: node depth (2,), delta: tyre deflection (2,)."""
        so = self.soil_t; rt = self.r_t; Bt = self.B_t
        dc = np.clip(delta, 0.0, 0.5 * rt)
        a = np.sqrt(2.0 * rt * dc - dc * dc)
        qa = self.q_of(self.rows_t, (s_t + a)[:, None], r)[:, 0]
        se = np.maximum(zg + qa, 0.0)
        hh = np.clip(rt - dc - se, 0.0, rt)
        xe = np.maximum(np.sqrt(rt * rt - hh * hh), a)
        l2 = xe - a
        span = np.minimum(1.15 * l2, 0.999 * rt - a)
        # flat part nodes on [0, a], arc nodes on [a, a+span]
        xf = 0.5 * a[:, None] * (GL_XI[None, :] + 1.0)
        wf = 0.5 * a[:, None] * GL_W[None, :]
        xa = a[:, None] + 0.5 * span[:, None] * (GL_XI[None, :] + 1.0)
        wa = 0.5 * span[:, None] * GL_W[None, :]
        qq = self.q_of(self.rows_t, s_t + np.concatenate([xf, xa], axis=1), r)
        qf = qq[:, :GL_N]; qa_ = qq[:, GL_N:]
        # flat part
        zxf = np.maximum(zg[:, None] + qf, 0.0)
        b1 = np.minimum(Bt, 2.0 * a)
        kc1 = np.divide(so["k_c"], b1, out=np.zeros_like(b1), where=b1 > 0)
        F1 = 2.0 * Bt * (kc1 + so["k_phi"]) * np.sum(wf * zxf ** so["n"], axis=1)
        # front arc
        zxa = zg[:, None] + qa_ - np.maximum(0.0, (rt - dc)[:, None] - np.sqrt(rt * rt - xa * xa))
        pos = zxa > 0.0
        zp = np.where(pos, zxa, 0.0)
        b2 = np.minimum(Bt, l2)
        kc2 = np.divide(so["k_c"], b2, out=np.zeros_like(b2), where=b2 > 0)
        p = (kc2 + so["k_phi"])[:, None] * zp ** so["n"]
        jj = rt * self.slip_t * (np.arcsin(xe / rt)[:, None] - np.arcsin(xa / rt))
        if RULES["clamp_j"]:
            jj = np.maximum(0.0, jj)
        tau = np.where(pos, (so["c"] + p * so["tanphi"]) * (1.0 - np.exp(-jj / self.Kshear)), 0.0)
        F2 = Bt * np.sum(wa * (p + tau * xa / np.sqrt(rt * rt - xa * xa)), axis=1)
        return F1 + F2

    # ------------------------------------------------------------ dynamics
    def deriv(self, t, y, want=False):
        q = y[:NDOF]; v = y[NDOF:2 * NDOF]
        zg = y[self.izg:self.izg + 2]
        r = self.ramp(t)
        s = self.s_offset + self.v0 * t
        s_t = s - self.wheelbase
        # seat
        ds = q[ZS] - (q[ZC] + self.l1 * q[PC] + self.b1 * q[TC])
        dds = v[ZS] - (v[ZC] + self.l1 * v[PC] + self.b1 * v[TC])
        Fs = self.k_s * ds + self.c_s * dds
        # cab mounts
        di = (q[ZC] + self.xc * q[PC] + self.yc * q[TC]) - (q[ZRF] + self.xr * q[PRF] + self.yc * q[TRF])
        ddi = (v[ZC] + self.xc * v[PC] + self.yc * v[TC]) - (v[ZRF] + self.xr * v[PRF] + self.yc * v[TRF])
        extra = None
        if self.mount == "rubber":
            Fc = self.k_r * di + self.c_r * ddi
        elif self.mount == "hydraulic":
            Fc = self.k_r * di + self.c_r * ddi + self.c_f * np.abs(ddi) * ddi
        else:
            w = y[self.iw:self.iw + 4]; wd = y[self.iw + 4:self.iw + 8]
            Fc = self.k_e * di + self.k_v * (di - w)
            wdd = (self.k_v * (di - w) - self.c_beta * np.abs(wd) * wd) / self.m_air
            extra = (wd, wdd)
        # articulation
        da = (q[ZRF] + self.xa * q[PRF]) - q[ZFF]
        dda = (v[ZRF] + self.xa * v[PRF]) - v[ZFF]
        Fa = self.k_a * da + self.c_a * dda
        # drum mounts
        ddj = q[ZFF] - q[ZD] + self.yd * (q[TFF] - q[TD])
        dddj = v[ZFF] - v[ZD] + self.yd * (v[TFF] - v[TD])
        Fd = self.k_d * ddj + self.c_d * dddj
        # drum soil
        Zj = q[ZD] + self.ys * q[TD]
        Fg = self.drum_forces(Zj, s, r)
        # tyres
        zh = q[ZRF] + self.xt * q[PRF] + self.yt * q[TRF]
        zhd = v[ZRF] + self.xt * v[PRF] + self.yt * v[TRF]
        delta = zh - zg
        Ft = self.tyre_forces(zg, delta, s_t, r)
        zgd = zhd - (Ft - self.k_t * delta) / self.c_t
        # generalised forces (MODEL.md 5)
        sFc = Fc.sum(); sFt = Ft.sum(); sFd = Fd.sum()
        Q = np.empty(NDOF)
        Q[ZS] = -Fs
        Q[ZC] = Fs - sFc
        Q[PC] = self.l1 * Fs - np.dot(self.xc, Fc)
        Q[TC] = self.b1 * Fs - np.dot(self.yc, Fc)
        Q[ZRF] = sFc - Fa - sFt
        Q[PRF] = np.dot(self.xr, Fc) - self.xa * Fa - self.xt * sFt
        Q[TRF] = np.dot(self.yc, Fc) - np.dot(self.yt, Ft)
        Q[ZFF] = Fa - sFd
        Q[TFF] = -np.dot(self.yd, Fd)
        Q[ZD] = sFd - Fg.sum()
        Q[TD] = np.dot(self.yd, Fd) - np.dot(self.ys, Fg)
        acc = (Q + self.grav) / self.mass
        dy = np.empty_like(y)
        dy[:NDOF] = v
        dy[NDOF:2 * NDOF] = acc
        if extra is not None:
            dy[self.iw:self.iw + 4] = extra[0]
            dy[self.iw + 4:self.iw + 8] = extra[1]
        dy[self.izg:self.izg + 2] = zgd
        if want:
            return dy, dict(Fg=Fg, Ft=Ft, Fc=Fc, di=di, tyre_res=Ft - self.k_t * delta, Q=Q)
        return dy

    # ------------------------------------------------------------ statics
    def static_residual(self, X):
        """X = [q(11), zg(2)]; residual = [Q+gravity (11, N or N*m), F_g - k_t*delta (2, N)]."""
        y = self.pack_static(X)
        dy, info = self.deriv(0.0, y, want=True)
        return np.concatenate([info["Q"] + self.grav, info["tyre_res"]])

    def pack_static(self, X):
        y = np.zeros(self.nstate)
        y[:NDOF] = X[:NDOF]
        y[self.izg:self.izg + 2] = X[NDOF:]
        if self.pneu:
            q = X[:NDOF]
            di = (q[ZC] + self.xc * q[PC] + self.yc * q[TC]) - (q[ZRF] + self.xr * q[PRF] + self.yc * q[TRF])
            y[self.iw:self.iw + 4] = di   # w = d in equilibrium
        return y

    def equilibrium(self, verbose=False):
        g = self.g
        # initial guess from the load path (drum ~2/3 of the weight)
        X = np.zeros(NDOF + 2)
        zd = 0.06; zt = 0.05
        X[ZD] = zd
        X[ZFF] = zd + 0.012
        X[ZRF] = X[ZFF]
        X[NDOF:] = zt
        X[ZRF] = zt + 0.04
        X[ZFF] = X[ZRF]
        X[ZC] = X[ZRF] + 0.02
        X[ZS] = X[ZC] + self.mass[ZS] * g / self.k_s
        # damped Newton with a central-difference Jacobian
        scale = np.ones(NDOF + 2) * 1e-7
        for it in range(200):
            R = self.static_residual(X)
            nr = np.max(np.abs(R))
            if verbose:
                print(f"newton {it}: max|R| = {nr:.3e}", file=sys.stderr)
            J = np.empty((NDOF + 2, NDOF + 2))
            for k in range(NDOF + 2):
                h = scale[k]
                Xp = X.copy(); Xp[k] += h
                Xm = X.copy(); Xm[k] -= h
                J[:, k] = (self.static_residual(Xp) - self.static_residual(Xm)) / (2 * h)
            dX = np.linalg.solve(J, -R)
            lam = 1.0
            while lam > 1e-4:
                Xn = X + lam * dX
                Rn = self.static_residual(Xn)
                if np.max(np.abs(Rn)) < nr or nr < 1e-9:
                    break
                lam *= 0.5
            X = Xn
            if np.max(np.abs(dX)) < 1e-15 or (nr < 1e-10 * self.weight and np.max(np.abs(dX)) < 1e-13):
                break
        R = self.static_residual(X)
        if np.max(np.abs(R)) > 1e-6 * self.weight:
            raise RuntimeError(f"equilibrium not found: residual {np.max(np.abs(R))}")
        self.X_eq = X
        return self.pack_static(X), R

    # ------------------------------------------------------------ modal (rubber, linearised)
    def modes(self):
        """Undamped modes about equilibrium with the tyre nodes condensed (k_t*delta = F_g)."""
        y0, _ = self.equilibrium()
        X0 = self.X_eq.copy()
        def Qcond(qv):
            # solve tyre nodes quasi-statically for given q
            X = X0.copy(); X[:NDOF] = qv
            for _ in range(50):
                R = self.static_residual(X)[NDOF:]
                J = np.empty((2, 2))
                for k in range(2):
                    Xp = X.copy(); Xp[NDOF + k] += 1e-8
                    Xm = X.copy(); Xm[NDOF + k] -= 1e-8
                    J[:, k] = (self.static_residual(Xp)[NDOF:] - self.static_residual(Xm)[NDOF:]) / 2e-8
                d = np.linalg.solve(J, -R)
                X[NDOF:] += d
                if np.max(np.abs(d)) < 1e-15:
                    break
            return self.static_residual(X)[:NDOF]
        K = np.empty((NDOF, NDOF))
        h = 1e-6
        for k in range(NDOF):
            qp = X0[:NDOF].copy(); qp[k] += h
            qm = X0[:NDOF].copy(); qm[k] -= h
            K[:, k] = -(Qcond(qp) - Qcond(qm)) / (2 * h)
        K = 0.5 * (K + K.T)
        Mi = 1.0 / np.sqrt(self.mass)
        A = Mi[:, None] * K * Mi[None, :]
        lam, V = np.linalg.eigh(A)
        f = np.sqrt(np.maximum(lam, 0)) / (2 * np.pi)
        phi = Mi[:, None] * V
        return f, phi

    # ------------------------------------------------------------ run
    def rk4_step(self, t, y, h, k1):
        k2 = self.deriv(t + 0.5 * h, y + 0.5 * h * k1)
        k3 = self.deriv(t + 0.5 * h, y + 0.5 * h * k2)
        k4 = self.deriv(t + h, y + h * k3)
        return y + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)

    def run(self, duration, out_path):
        y, R = self.equilibrium()
        self.eq_residual = R
        nt = int(round(duration / self.tick))
        h = self.tick / self.substeps
        zrf_eq = self.xr * 0.0 + (y[ZRF] + self.xr * y[PRF] + self.yc * y[TRF])
        out = np.empty((nt, 12))
        for k in range(nt):
            t = k * self.tick
            k1 = self.deriv(t, y)
            acc = k1[NDOF:2 * NDOF]
            floors = acc[ZC] + self.xc * acc[PC] + self.yc * acc[TC]
            rfd = (y[ZRF] + self.xr * y[PRF] + self.yc * y[TRF]) - zrf_eq
            out[k, 0] = k / round(1.0 / self.tick)
            out[k, 1] = acc[ZS]; out[k, 2] = acc[PC]; out[k, 3] = acc[TC]
            out[k, 4:8] = floors
            out[k, 8:12] = rfd
            for sub in range(self.substeps):
                ts = t + sub * h
                if sub > 0:
                    k1 = self.deriv(ts, y)
                y = self.rk4_step(ts, y, h, k1)
            if not np.all(np.isfinite(y)):
                raise RuntimeError(f"state not finite at t={t}")
        hdr = ("t_s,seat_accel_m_s2,cab_pitch_accel_rad_s2,cab_roll_accel_rad_s2,floor1_accel_m_s2,"
               "floor2_accel_m_s2,floor3_accel_m_s2,floor4_accel_m_s2,rf_mount1_disp_m,rf_mount2_disp_m,"
               "rf_mount3_disp_m,rf_mount4_disp_m")
        with open(out_path, "w") as f:
            f.write(hdr + "\n")
            for row in out.tolist():
                f.write(",".join(repr(x) for x in row) + "\n")
        return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--terrain-file", required=False)
    ap.add_argument("--mount", choices=["rubber", "hydraulic", "pneumatic"], default="rubber")
    ap.add_argument("--duration", type=float, default=None)
    ap.add_argument("--out")
    ap.add_argument("--rig", default="rig/xs120.toml")
    ap.add_argument("--scenario", default="rig/scenarios/travel.toml")
    ap.add_argument("--modes", action="store_true", help="print linearised undamped frequencies and exit")
    ap.add_argument("--statics", action="store_true", help="print the static equilibrium and exit")
    a = ap.parse_args()
    with open(a.rig, "rb") as f:
        rig = tomllib.load(f)
    with open(a.scenario, "rb") as f:
        scen = tomllib.load(f)
    m = Model(rig, scen, a.mount, a.terrain_file)
    if a.modes:
        f, phi = m.modes()
        names = ["z_s", "z_c", "phi_c", "theta_c", "z_rf", "phi_rf", "theta_rf", "z_ff", "theta_ff", "z_d", "theta_d"]
        for i in range(NDOF):
            ke = m.mass * phi[:, i] ** 2
            ke /= ke.sum()
            dom = ", ".join(f"{names[j]} {ke[j]*100:.0f}%" for j in np.argsort(-ke)[:3] if ke[j] > 0.05)
            print(f"{f[i]:10.4f} Hz  {dom}")
        return
    if a.statics:
        y, R = m.equilibrium(verbose=True)
        _, info = m.deriv(0.0, y, want=True)
        names = ["z_s", "z_c", "phi_c", "theta_c", "z_rf", "phi_rf", "theta_rf", "z_ff", "theta_ff", "z_d", "theta_d"]
        for n, x in zip(names, y[:NDOF]):
            print(f"{n:9s} {x!r}")
        print("z_g", y[m.izg:m.izg + 2].tolist())
        print("drum soil forces", info["Fg"].tolist(), "tyre forces", info["Ft"].tolist())
        print("cab mount forces", info["Fc"].tolist())
        print("max residual", np.max(np.abs(R)), "N; weight", m.weight)
        return
    if a.duration is None:
        a.duration = val(scen["scenario"], "duration", "s")
    if not a.out or not a.terrain_file:
        ap.error("--terrain-file and --out are required for a run")
    c0 = time.process_time()
    m.run(a.duration, a.out)
    c1 = time.process_time()
    print(f"{a.mount}: {a.duration} s simulated in {c1-c0:.2f} CPU-s "
          f"({(c1-c0)/a.duration:.3f} CPU-s per simulated s); equilibrium residual "
          f"{np.max(np.abs(m.eq_residual)):.3e} N", file=sys.stderr)


if __name__ == "__main__":
    main()
