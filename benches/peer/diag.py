#!/usr/bin/env python3
"""Which branches of the soil rules does a run exercise?  (counts over the k1 evaluations)
usage: diag.py TERRAIN MOUNT DURATION [SCENARIO]"""
import sys, tomllib
import numpy as np
sys.path.insert(0, __file__.rsplit("/", 1)[0])
import roller_peer as rp
terr, mount, dur = sys.argv[1:4]
scen = sys.argv[4] if len(sys.argv) > 4 else "rig/scenarios/travel.toml"
m = rp.Model(tomllib.load(open("rig/xs120.toml", "rb")), tomllib.load(open(scen, "rb")), mount, terr)
C = dict(evals=0, drum_beyond_l0=0, drum_zero=0, tyre_flat_neg=0, tyre_beyond_xe=0, tyre_delta_out=0,
         tyre_l2_zero=0, drum_span_capped=0, tyre_span_capped=0)
od, ot = m.drum_forces, m.tyre_forces
def drum(Z, s, r):
    C["evals"] += 1
    rd = m.r_d
    q0 = m.q_of(m.rows_d, np.full((2, 1), s), r)[:, 0]
    shat = np.clip(Z + q0, 0, rd); l0 = np.sqrt(rd * rd - (rd - shat) ** 2)
    xend = np.minimum(1.15 * l0, 0.999 * rd)
    C["drum_span_capped"] += int(np.any(1.15 * l0 > 0.999 * rd))
    x = 0.5 * xend[:, None] * (rp.GL_XI[None, :] + 1)
    zx = Z[:, None] + m.q_of(m.rows_d, s + x, r) - (rd - np.sqrt(rd * rd - x * x))
    C["drum_beyond_l0"] += int(np.any((zx > 0) & (x > l0[:, None])))
    F = od(Z, s, r)
    C["drum_zero"] += int(np.any(F == 0))
    return F
def tyre(zg, delta, s_t, r):
    rt = m.r_t
    C["tyre_delta_out"] += int(np.any((delta < 0) | (delta > rt / 2)))
    dc = np.clip(delta, 0, rt / 2); a = np.sqrt(2 * rt * dc - dc * dc)
    xf = 0.5 * a[:, None] * (rp.GL_XI[None, :] + 1)
    C["tyre_flat_neg"] += int(np.any(zg[:, None] + m.q_of(m.rows_t, s_t + xf, r) < 0))
    qa = m.q_of(m.rows_t, (s_t + a)[:, None], r)[:, 0]
    se = np.maximum(zg + qa, 0); hh = np.clip(rt - dc - se, 0, rt)
    xe = np.maximum(np.sqrt(rt * rt - hh * hh), a); l2 = xe - a
    C["tyre_l2_zero"] += int(np.any(l2 <= 0))
    C["tyre_span_capped"] += int(np.any(1.15 * l2 > 0.999 * rt - a))
    span = np.minimum(1.15 * l2, 0.999 * rt - a)
    xa = a[:, None] + 0.5 * span[:, None] * (rp.GL_XI[None, :] + 1)
    zxa = zg[:, None] + m.q_of(m.rows_t, s_t + xa, r) - np.maximum(0, (rt - dc)[:, None] - np.sqrt(rt * rt - xa * xa))
    C["tyre_beyond_xe"] += int(np.any((zxa > 0) & (xa > xe[:, None])))
    return ot(zg, delta, s_t, r)
m.drum_forces, m.tyre_forces = drum, tyre
import os
m.run(float(dur), os.devnull)
print(mount, dur, "s:", C)
