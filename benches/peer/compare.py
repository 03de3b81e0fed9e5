#!/usr/bin/env python3
"""Compare a peer CSV with a roller-hil CSV: normalised RMS difference and correlation per signal."""
import sys
import numpy as np

SIG = ["seat_accel_m_s2", "cab_pitch_accel_rad_s2", "cab_roll_accel_rad_s2", "floor1_accel_m_s2",
       "floor2_accel_m_s2", "floor3_accel_m_s2", "floor4_accel_m_s2",
       "rf_mount1_disp_m", "rf_mount2_disp_m", "rf_mount3_disp_m", "rf_mount4_disp_m"]


def load(p):
    with open(p) as f:
        hdr = f.readline().strip().split(",")
    d = np.loadtxt(p, delimiter=",", skiprows=1)
    return {h: d[:, i] for i, h in enumerate(hdr)}


def main():
    a = load(sys.argv[1]); b = load(sys.argv[2])
    windows = [(float(w.split(":")[0]), float(w.split(":")[1])) for w in (sys.argv[3:] or ["5:15", "0:2"])]
    n = min(len(a["t_s"]), len(b["t_s"]))
    t = b["t_s"][:n]
    assert np.allclose(a["t_s"][:n], t)
    for (t0, t1) in windows:
        m = (t >= t0 - 1e-9) & (t < t1 - 1e-9)
        print(f"window {t0}-{t1} s ({m.sum()} rows)")
        print(f"  {'signal':24s} {'nRMSdiff':>10s} {'corr':>14s} {'rms(ref)':>11s}")
        for s in SIG:
            x = a[s][:n][m]; y = b[s][:n][m]
            d = np.sqrt(np.mean((x - y) ** 2)) / np.sqrt(np.mean(y ** 2))
            c = np.corrcoef(x, y)[0, 1]
            print(f"  {s:24s} {d:10.3e} {c:14.10f} {np.sqrt(np.mean(y**2)):11.4e}")
    # first divergence: relative to the signal's running scale
    print("first time |a-b| > 1e-6 * rms(b over 0-15 s) per signal:")
    for s in SIG:
        x = a[s][:n]; y = b[s][:n]
        sc = np.sqrt(np.mean(y ** 2))
        i = np.nonzero(np.abs(x - y) > 1e-6 * sc)[0]
        print(f"  {s:24s} {t[i[0]] if len(i) else None}")


if __name__ == "__main__":
    main()
