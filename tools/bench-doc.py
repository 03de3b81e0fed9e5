#!/usr/bin/env python3
"""Writes docs/benchmarks.md from the benchmark results in benches/results/.

    python3 tools/bench-doc.py            # (re)write docs/benchmarks.md
    python3 tools/bench-doc.py --check    # exit 1 if docs/benchmarks.md is out of date

Reads tick.json, loop.json and transport.json (written by `cargo bench`),
instructions.json (written by `python3 benches/instructions.py`),
chaos.md (written by `python3 benches/chaos.py`) and study-*.md (the
`study.md` of `roller-hil study`). A missing file gives a "not measured"
note instead of a table. The explanations come from the benches' `//!`
headers and the README. Python 3 standard library only; the output depends
on the input files alone, so running it twice gives the same bytes.
"""

import argparse
import glob
import json
import os
from math import floor, log10
import re
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RESULTS = os.path.join(ROOT, "benches", "results")
OUT = os.path.join(ROOT, "docs", "benchmarks.md")

# Targets stated in the README that are not stored in a results file.
LOOP_P99_RATIO_TARGET = 1.5


def load_json(name):
    path = os.path.join(RESULTS, name)
    if not os.path.exists(path):
        return None
    with open(path, encoding="utf-8") as f:
        return json.load(f)


def read_text(path):
    with open(path, encoding="utf-8") as f:
        return f.read()


def sig(x, digits=3):
    """x to `digits` significant figures, without exponent or trailing zeros
    beyond what the precision gives (17.64 -> 17.6, 56.0 -> 56.0, 0.8182 -> 0.818)."""
    if x is None:
        return "–"
    if x == 0:
        return "0"
    decimals = max(0, digits - 1 - int(floor(log10(abs(x)))))
    return f"{x:.{decimals}f}"


def group(n):
    """An integer with thin groups of three: 300602 -> 300 602."""
    s = f"{int(round(n)):d}"
    neg = s.startswith("-")
    s = s.lstrip("-")
    parts = []
    while len(s) > 3:
        parts.insert(0, s[-3:])
        s = s[:-3]
    parts.insert(0, s)
    return ("-" if neg else "") + " ".join(parts)


def us(x):
    """A duration given in µs, in µs below 1 ms and in ms above."""
    if x is None:
        return "–"
    if abs(x) >= 1000:
        return f"{sig(x / 1000)} ms"
    if float(x).is_integer():
        return f"{x:.0f} µs"
    if round(x, 1) == x:  # a histogram quantile: 0.1 µs bins below 100 µs
        return f"{x:.1f} µs"
    return f"{sig(x)} µs"


def ns(x):
    if x is None or x != x:  # None or NaN
        return "–"
    return f"{x:.0f} ns"


def table(header, rows):
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def met(ok):
    return "met" if ok else "**not met**"


def not_measured(s, what, command):
    """The section `s` (its lines so far) ending in a note that `what` is missing."""
    note = f"_Not measured: `benches/results/{what}` is missing. Run `{command}`, then this script._\n"
    return "\n".join(s) + "\n" + note


# ---------------------------------------------------------------- sections


def paragraph(s, text):
    """Appends a blank line and `text` to the lines `s`."""
    s.append("")
    s.append(text)


def heading(title, text):
    """A section's heading and its opening paragraph, as lines."""
    return [f"## {title}", "", text, ""]


def tick_section():
    d = load_json("tick.json")
    s = heading(
        "Tick cost",
        "`cargo bench --bench tick` measures the cost of one 1 ms control tick "
        "(median, p99, max) for each scenario × mount, the RK4 substeps included "
        "(4 per tick in compaction), and the real-time factor of a full 55 s "
        "offline run. Timing is per tick with a monotonic clock after a warm-up "
        "past the start-up ramp. Travel/rubber is measured first and again last, "
        "so the machine's drift during the run is visible in the same file. "
        "Results: `benches/results/tick.json`.",
    )
    if d is None:
        return not_measured(s, "tick.json", "cargo bench --bench tick")
    t = d.get("targets", {})
    ticks = d.get("ticks", [])
    travel = [r for r in ticks if r["scenario"] == "travel"]
    compact = [r for r in ticks if r["scenario"].startswith("compact")]
    summary = []
    if travel:
        p = max(r["p99_us"] for r in travel)
        tgt = t.get("travel_p99_us")
        summary.append(
            f"- Travel, worst p99: {sig(p)} µs per tick"
            + (f" (target ≤ {tgt:g} µs: {met(p <= tgt)})" if tgt is not None else "")
        )
    if compact:
        p = max(r["p99_us"] for r in compact)
        tgt = t.get("compaction_p99_us")
        summary.append(
            f"- Compaction, worst p99: {sig(p)} µs per tick"
            + (f" (target ≤ {tgt:g} µs: {met(p <= tgt)})" if tgt is not None else "")
        )
    for r in d.get("offline", []):
        cli = r.get("simulate_cli_real_time_factor")
        line = (
            f"- A {r['duration_s']:g} s offline run, {r['scenario']} / {r['mount']}: "
            f"{r['real_time_factor']:.0f}× real time on one thread"
            + (f", `simulate` to a file {cli:.0f}×" if cli is not None else "")
        )
        key = "offline_travel_real_time_factor" if r["scenario"] == "travel" else "offline_compaction_real_time_factor"
        tgt = t.get(key)
        best = max(r["real_time_factor"], cli or 0.0)
        if tgt is not None:
            line += f" (target ≥ {tgt:.0f}×: {met(best >= tgt)})"
        summary.append(line)
    s += summary
    s.append("")
    s.append(
        f"Measured on: {d.get('cpu', '?')}, {d.get('threads_available', '?')} threads; "
        f"{group(d.get('warmup_ticks', 0))} warm-up ticks, "
        f"{group(d.get('measured_ticks', 0))} measured ticks per combination."
    )
    s.append("")
    s.append(
        table(
            ["scenario", "mount", "median", "p99", "max", "mean"],
            [
                [r["scenario"], r["mount"], us(r["median_us"]), us(r["p99_us"]), us(r["max_us"]), us(r["mean_us"])]
                for r in ticks
            ],
        )
    )
    s.append("")
    s.append(
        table(
            ["offline run", "mount", "simulated", "real-time factor, one thread", "`simulate` to a file"],
            [
                [r["scenario"], r["mount"], f"{r['duration_s']:g} s", f"{r['real_time_factor']:.1f}×",
                 f"{r['simulate_cli_real_time_factor']:.1f}×" if r.get("simulate_cli_real_time_factor") else "—"]
                for r in d.get("offline", [])
            ],
        )
    )
    a = d.get("after_sleep")
    if a:
        paragraph(
            s,
            f"As the 1 kHz loop runs it, after a {a['sleep_ms']:g} ms sleep, a {a['scenario']} / {a['mount']} tick "
            f"took {us(a['median_us'])} (median), against back to back above: its caches and branch "
            f"predictors had gone cold. Rehearsed in a {a['rehearse_window_us']:g} µs window before the "
            f"deadline (`[loop] spin_us`), it took {us(a['rehearsed_median_us'])}.",
        )
    n = d.get("noise")
    if n:
        paragraph(
            s,
            f"Drift: the travel/rubber median was {n['travel_rubber_median_start_us']} µs at the start "
            f"and {n['travel_rubber_median_end_us']} µs at the end "
            f"({100 * n['relative_drift']:.2f} %).",
        )
    return "\n".join(s) + "\n"


def instructions_section():
    d = load_json("instructions.json")
    s = heading(
        "Instructions per tick",
        "`python3 benches/instructions.py` counts the instructions of `roller-hil simulate` "
        "with callgrind, split between the model thread and the CSV thread, per tick. A count "
        "does not move with the load on the host, so it shows a change of 1 % that the timings "
        "above cannot; it is not a time (a division counts as one instruction). "
        "Results: `benches/results/instructions.json`.",
    )
    if d is None:
        return not_measured(s, "instructions.json", "python3 benches/instructions.py")
    rows = [
        [r["scenario"], r["mount"], group(r["model_thread_instructions_per_tick"]),
         group(r["csv_thread_instructions_per_tick"]), f"{r['duration_s']:g} s"]
        for r in d.get("runs", [])
    ]
    s.append(table(["scenario", "mount", "model thread, instr/tick", "CSV thread, instr/tick", "span"], rows))
    s.append("")
    s.append(f"- Measured at commit `{d.get('commit', '?')}` with {d.get('tool', 'callgrind')}.")
    return "\n".join(s) + "\n"


def spin_rows(sp):
    """The loop run with `[loop] spin_us`: its lateness and compute rows."""
    if not sp:
        return []
    lat, comp, w = sp.get("lateness_us", {}), sp.get("compute_us", {}), sp.get("spin_us")
    return [
        [f"loop wake-up lateness, spin_us = {w:g}", us(lat.get("p50")), us(lat.get("p99")), us(lat.get("max"))],
        [f"tick compute, spin_us = {w:g} (tick rehearsed)", us(comp.get("p50")), us(comp.get("p99")), us(comp.get("max"))],
    ]


def compute_split(s, split):
    """Where the tick compute goes: the model alone and the I/O alone."""
    if not split:
        return
    s.append("")
    s.append("Where the compute goes: the same loop run with one half of the tick only, sleeping and spinning "
             "(50 µs) as above: the model alone (nothing encoded or queued), and the codec, TX ring and TX "
             "thread alone (one fixed tick's outputs, no model). The means add up to the whole tick's:")
    s.append("")
    rows = []
    for key, what in [("model_sleeping", "model alone, sleeping"), ("io_sleeping", "codec and queues alone, sleeping"),
                      ("model_spinning", "model alone, spin_us = 50"),
                      ("io_spinning", "codec and queues alone, spin_us = 50"),
                      ("fixed_work_spinning", "fixed arithmetic as long as the whole tick's mean, spin_us = 50")]:
        c = split.get(key, {}).get("compute_us", {})
        if c:
            rows.append([what, us(c.get("mean")), us(c.get("p50")), us(c.get("p99")), us(c.get("max"))])
    fixed = split.get("fixed_work_spinning")
    s.append(table(["tick compute", "mean", "p50", "p99", "max"], rows))
    s.append("")
    if fixed:
        s.append("The last row is the machine's own share of a p99 of a few µs, as cyclictest is for the "
                 "lateness: a chain of multiply-adds from registers, the same every tick, run in the same loop "
                 "(no model, no I/O). Its p99 above its mean is what this machine adds to any work of that length; "
                 "what the whole tick adds beyond that is the tick's own: its work varies a little from tick to "
                 "tick, and it reads memory that may have gone cold since the last one.")
        s.append("")


def intrinsic_paragraph(s, d):
    """The spinning loop's compute with most of the machine's noise taken out."""
    it, sp = d.get("loop_spin_intrinsic"), d.get("loop_spin", {})
    if not it:
        return
    c = it.get("compute_us", {})
    s.append(
        f"- Without most of the machine's noise: the spinning whole loop was run {it.get('runs', '?')} times. "
        "Model and codec are deterministic, so tick k does the same work in every run while a stall hits it in "
        "one run at a time; the minimum over the runs of each tick's compute keeps the spread of the work and "
        "drops most of the machine's (not in a loaded spell that outlasts all the runs: the minimum keeps that). "
        f"Over {group(it.get('ticks', 0))} ticks: mean {us(c.get('mean'))}, "
        f"p50 {us(c.get('p50'))}, p99 {us(c.get('p99'))}, p99.9 {us(c.get('p999'))} "
        f"(the first run alone: p99 {us(sp.get('compute_us', {}).get('p99'))}). "
        f"Issue 13's target, a p99 of at most {LOOP_COMPUTE_P99_TARGET_US} µs (22 µs ÷ 5), is judged on the "
        f"plain runs above: {met((sp.get('compute_us', {}).get('p99') or 1e9) <= LOOP_COMPUTE_P99_TARGET_US)}."
    )


def loop_section():
    d = load_json("loop.json")
    s = ["## Loop timing", ""]
    s.append(
        "`cargo bench --bench loop` (as root, or with `CAP_SYS_NICE`, for "
        "`SCHED_FIFO`) runs the loop for 60 s at 1 kHz on the host with the full "
        "encoder and a TX thread on the null bus, then `cyclictest` (Debian "
        "`rt-tests`) with the same period and priority in the same session. It "
        "measures the loop's wake-up lateness (p50, p99, max) next to "
        "cyclictest's, the tick compute time including the codec and ring "
        "pushes, and the codec's cost per frame. `ROLLER_BENCH_SECONDS` shortens "
        "the runs. Results: `benches/results/loop.json` (the stored run was "
        "taken after every loop queue became an `rtrb` ring)."
    )
    s.append("")
    if d is None:
        return not_measured(s, "loop.json", "cargo bench --bench loop")
    lp, ct = d.get("loop", {}), d.get("cyclictest", {})
    lat, comp = lp.get("lateness_us", {}), lp.get("compute_us", {})
    s.append(
        table(
            ["", "p50", "p99", "max"],
            [
                ["loop wake-up lateness", us(lat.get("p50")), us(lat.get("p99")), us(lat.get("max"))],
                ["cyclictest", us(ct.get("p50_us")), us(ct.get("p99_us")), us(ct.get("max_us"))],
                ["tick compute (codec and ring pushes included)", us(comp.get("p50")), us(comp.get("p99")), us(comp.get("max"))],
            ]
            + spin_rows(d.get("loop_spin", {}))
            + spin_rows(d.get("loop_poll", {})),
        )
    )
    s.append("")
    ratio = d.get("p99_ratio")
    if ratio is not None:
        s.append(
            f"- p99 ratio, loop / cyclictest: {ratio:.2f} "
            f"(target ≤ {LOOP_P99_RATIO_TARGET}: {met(ratio <= LOOP_P99_RATIO_TARGET)})."
        )
    s.append(
        f"- The maxima are the shared VM's hypervisor stalls, which cyclictest sees too."
    )
    sp = d.get("loop_spin")
    if sp:
        s.append(
            f"- The `spin_us = {sp.get('spin_us', 0):g}` rows are a second run of the same loop, right after the "
            f"first: it wakes that long before each deadline, rehearses the tick and spins to the deadline "
            f"({sp.get('overruns', '?')} overruns, {sp.get('skipped_ticks', '?')} skipped ticks). Its TX thread "
            "anticipates each tick in the same window (`rt::ring::Receiver::anticipate`), so the loop's `notify` "
            "finds it awake: an atomic swap, not a futex wake. The rehearsal runs the model and the encoder (the last tick's frames, encoded and dropped), so both start the tick warm."
        )
    po = d.get("loop_poll")
    if po:
        s.append(
            f"- The `spin_us = {po.get('spin_us', 0):g}` rows are a third run, spinning through half of each "
            f"period, the most `spin_us` allows ({po.get('overruns', '?')} overruns). On this VM the tick after a "
            "sleep runs slower the longer the sleep was: in one probe run the model step took 3.9 µs when the "
            "threads never slept, 4.5 µs after 0.2 ms of sleep, 5.6 µs after 0.5 ms, 6.8 µs after 0.8 ms and 8.0 µs after a whole "
            "period, and a sleeping TX thread cost the loop a futex wake of about 5 µs. Spinning costs the "
            "cores it spins on; it suits a rig PC with a core of its own for each thread."
        )
    compute_split(s, d.get("compute_split"))
    intrinsic_paragraph(s, d)
    s.append(
        f"- Loop run: {lp.get('seconds', '?')} s, {group(lp.get('ticks', 0))} ticks, "
        f"{lp.get('overruns', '?')} overruns, {lp.get('skipped_ticks', '?')} skipped ticks, "
        f"{group(lp.get('tx_frames', 0))} frames sent, mean lateness {sig(lat.get('mean'))} µs; "
        f"cyclictest {group(ct.get('samples', 0))} samples."
    )
    setup = lp.get("rt_setup", [])
    if setup:
        s.append(
            "- Real-time setup: "
            + "; ".join(f"{x['note']} ({'granted' if x.get('granted') else 'refused'})" for x in setup)
            + "."
        )
    s.append(f"- CPU: {d.get('cpu', '?')}.")
    if d.get("note"):
        s.append(f"- Conditions: {d['note']}.")
    codec = d.get("codec")
    if codec:
        s.append("")
        s.append("Codec cost per frame. Validate + decode is the full receive path (length and E2E check, then decode), measured for the messages the bridge receives; – for those it only sends:")
        s.append("")
        s.append(
            table(
                ["message", "signals", "encode", "decode", "validate + decode"],
                [
                    [f"`{r['message']}`", r["signals"], ns(r["encode_ns"]), ns(r["decode_ns"]), ns(r["validate_decode_ns"])]
                    for r in codec.get("per_message", [])
                ],
            )
        )
        if codec.get("tick_encode_ns") is not None:
            s.append("")
            s.append(
                f"One whole tick's frames (the five 1 kHz messages and the status) encode in "
                f"{ns(codec['tick_encode_ns'])}."
            )
    return "\n".join(s) + "\n"


# Issue 13's target for the loop's compute p99: the 22 µs measured before it, ÷ 5.
LOOP_COMPUTE_P99_TARGET_US = 4.4

# Issue 13's targets for the bridge path (loopback, 1 kHz).
BRIDGE_P50_TARGET_US = 40
BRIDGE_P99_TARGET_US = 120


def path_rows(label, b, ba, z, c):
    """Table rows for the bridge path (and its anticipating run), raw zenoh
    and CAN over zenoh; a missing measurement gives no row."""
    rows = []
    if b:
        lag = b.get("publish_lag_us", {})
        rows.append([f"bridge path, tick wake-up to subscriber{label}", us(b.get("p50_us")), us(b.get("p99_us")),
                     us(b.get("max_us")), f"{group(b.get('samples', 0))} of {group(b.get('sent', 0))} ticks"])
        rows.append([f"of which wake-up to the tick's last put{label}", us(lag.get("p50")), us(lag.get("p99")),
                     us(lag.get("max")), "(publisher thread)"])
    if ba:
        rows.append([f"bridge path, the publisher anticipating ticks in a 50 µs window{label}", us(ba.get("p50_us")),
                     us(ba.get("p99_us")), us(ba.get("max_us")),
                     f"{group(ba.get('samples', 0))} of {group(ba.get('sent', 0))} ticks"])
    if z:
        rows.append([f"zenoh, one sample per tick{label}", us(z.get("p50_us")), us(z.get("p99_us")),
                     us(z.get("max_us")), f"{group(z.get('samples', 0))} of {group(z.get('sent', 0))} samples"])
    if c:
        rows.append([f"CAN over zenoh, four setpoint frames per batch{label}", us(c.get("p50_us")),
                     us(c.get("p99_us")), us(c.get("max_us")),
                     f"{group(c.get('sets', 0))} of {group(c.get('sent_sets', 0))} sets, "
                     f"{group(c.get('frames_received', 0))} frames"])
    return rows


def floor_rows(label, fl):
    """Table rows for the TCP and hand-off floors."""
    t, h, ha = fl.get("tcp_loopback", {}), fl.get("thread_handoff", {}), fl.get("thread_handoff_anticipating", {})
    rows = [
        [f"TCP loopback, one write to a blocked read (no zenoh){label}", us(t.get("p50_us")), us(t.get("p99_us")),
         us(t.get("max_us")), group(t.get("samples", 0))],
        [f"thread hand-off, ring push and unpark to the woken consumer{label}", us(h.get("p50_us")),
         us(h.get("p99_us")), us(h.get("max_us")), group(h.get("samples", 0))],
    ]
    if ha:
        rows.append([f"the same, the consumer anticipating in a 50 µs window{label}", us(ha.get("p50_us")),
                     us(ha.get("p99_us")), us(ha.get("max_us")), group(ha.get("samples", 0))])
    return rows


def realtime_paragraphs(s, d):
    """The bridge path and floors again with the loop real-time."""
    rt = d.get("realtime_loop")
    if not rt:
        return
    label = ", loop real-time"
    rows = path_rows(label, rt.get("bridge_path", {}), rt.get("bridge_path_anticipating", {}),
                     rt.get("zenoh_latency", {}), rt.get("can_over_zenoh_latency", {}))
    rows += floor_rows(label, rt.get("floors", {}))
    s.append("")
    s.append("The same, last in the run, with the loop's stand-in at `SCHED_FIFO` 80 as every shipped "
             "launch file runs the loop (`[realtime] sched_fifo_priority = 80`); that holds "
             "`/dev/cpu_dma_latency` at 0 for the process, so an idle vCPU polls instead of halting "
             "(`haltpoll`), and a wake-up no longer waits for the hypervisor to resume it:")
    s.append("")
    s.append(table(["loopback latency at 1 kHz, loop real-time", "p50", "p99", "max", "received"], rows))
    s.append("")
    for key, what in [("bridge_path", "sleeping"), ("bridge_path_anticipating", "anticipating")]:
        b = rt.get(key, {})
        if b.get("p50_us") is not None:
            ok = b["p50_us"] <= BRIDGE_P50_TARGET_US and b["p99_us"] <= BRIDGE_P99_TARGET_US
            s.append(f"- Bridge path, loop real-time, publisher {what}: p50 {us(b['p50_us'])}, p99 {us(b['p99_us'])} "
                     f"(targets ≤ {BRIDGE_P50_TARGET_US} µs and ≤ {BRIDGE_P99_TARGET_US} µs: {met(ok)}).")
    r = rt.get("can_over_zenoh_vs_raw_p50_ratio")
    if r is not None:
        s.append(f"- CAN over zenoh at p50, loop real-time: {r:.2f} × raw zenoh, same run.")
    s.append("- Without the real-time loop (the rows above) the sleeping path keeps two idle wake-ups of "
             "~25-35 µs each, the hand-off and the TCP read, and cannot meet the p50 target.")


def transport_section():
    d = load_json("transport.json")
    s = ["## Transport", ""]
    s.append(
        "`cargo bench --bench transport` measures zenoh publish-to-receive latency "
        "on loopback at 1 kHz (p50, p99), the same for CAN over zenoh (a tick's "
        "four setpoint frames as one batch, sent through `ZenohBus` as the TX "
        "thread does and received as the bus delivers to the session's RX sink, "
        "in zenoh's callback), the bridge's own path (a 1 kHz producer "
        "pushes tick records into the zenoh ring and notifies, as the loop does; "
        "the bridge's publisher thread, `zenoh_io::run`, publishes them; a "
        "subscriber times each tick's seat sample against the tick's wake-up), "
        "MCAP recorder throughput, and replay "
        "timing error over a long log (a 1 kHz candump log replayed at 1× with "
        "`--sched-fifo 80` onto the null bus). `ROLLER_BENCH_SECONDS` (default 60) "
        "sets the zenoh and replay durations. Results: `benches/results/transport.json`."
    )
    s.append("")
    if d is None:
        return not_measured(s, "transport.json", "cargo bench --bench transport")
    ll = d.get("low_latency_transport", {})
    rows = path_rows("", d.get("bridge_path", {}), d.get("bridge_path_anticipating", {}),
                     d.get("zenoh_latency", {}), d.get("can_over_zenoh_latency", {}))
    rows += path_rows(" (low-latency transport)", ll.get("bridge_path", {}), {},
                      ll.get("zenoh_latency", {}), ll.get("can_over_zenoh_latency", {}))
    if rows:
        s.append(table(["loopback latency at 1 kHz", "p50", "p99", "max", "received"], rows))
        s.append("")
    fl = d.get("floors", {})
    if fl:
        s.append(table(["floor at 1 kHz, same run", "p50", "p99", "max", "samples"], floor_rows("", fl)))
        s.append("")
        s.append("- The floors bound what any socket transport can do here: a sample sent at 1 kHz wakes a "
                 "sleeping reader (TCP row), and the bridge's publisher is a thread the loop wakes (hand-off "
                 "row). The bridge path crosses both.")
    r = d.get("can_over_zenoh_vs_raw_p50_ratio")
    if r is not None:
        s.append(f"- CAN over zenoh at p50: {r:.2f} × raw zenoh, same run.")
    rl = ll.get("can_over_zenoh_vs_raw_p50_ratio")
    if rl is not None:
        s.append(f"- CAN over zenoh at p50, low-latency transport: {rl:.2f} × raw zenoh, same run.")
    if ll:
        s.append("- The low-latency rows are `[zenoh] low_latency = true` (zenoh's low-latency unicast "
                 "transport, QoS off) in the same run: the sending thread writes the sample to the link "
                 "instead of handing it to zenoh's TX task.")
    rt = d.get("zenoh_runtime")
    if rt:
        s.append(f"- zenoh's runtimes: `ZENOH_RUNTIME='{rt}'`, as the binary sets them unless the user "
                 "does (`io::zenoh_io::RUNTIME`): every runtime handed over to one worker thread, so "
                 "that a sample crosses no thread inside zenoh on either side.")
    realtime_paragraphs(s, d)
    rec = d.get("recorder")
    if rec:
        s.append(
            f"- MCAP recorder: {group(rec['ticks'])} ticks ({group(rec['messages'])} messages) in "
            f"{sig(rec['seconds'])} s: {group(rec['ticks_per_s'])} ticks/s, "
            f"{group(rec['messages_per_s'])} messages/s, {rec['headroom_vs_1khz']:.0f} × the 1 kHz need, "
            f"{rec['bytes_per_tick']:.0f} bytes per tick."
        )
    rp = d.get("replay")
    if rp and "error" in rp:
        s.append(f"- Replay: not measured ({rp['error'].strip()}).")
    elif rp:
        lat = rp.get("lateness_us", {})
        s.append(
            f"- Replay: {group(rp['events'])} frames over {sig(rp['span_s'])} s at {rp['speed']:g}×: "
            f"duration error {us(rp['duration_error_s'] * 1e6)}, lateness p50 {us(lat.get('p50'))}, "
            f"p99 {us(lat.get('p99'))}, max {us(lat.get('max'))}; "
            f"{group(rp.get('can_sent', 0))} frames sent, {rp.get('can_errors', 0)} errors."
        )
    return "\n".join(s) + "\n"


def embed(md):
    """An embedded Markdown file: headings two levels down (# -> ###), so they
    nest under this page's sections, and a blank line before every table that
    follows a line of text (some renderers need it)."""
    out = []
    for line in md.splitlines():
        if line.startswith("#"):
            line = "##" + line
        if line.startswith("|") and out and out[-1].strip() and not out[-1].startswith("|"):
            out.append("")
        out.append(line)
    return "\n".join(out)


def chaos_section():
    path = os.path.join(RESULTS, "chaos.md")
    s = ["## Chaos", ""]
    s.append(
        "`python3 benches/chaos.py` measures how chaotic each scenario is "
        "(MODEL.md §12) on one shared terrain file (seed 1): the normalised RMS "
        "difference `rms(a − b)/rms(a)` per time window between a run and the run "
        "on the road perturbed by 1e-9 m of uniform noise per grid point, the "
        "spread (sample sd / mean) of the weighted RMS over 7 runs perturbed by "
        "1e-6 m, and the drum-hop ticks. What the figures mean for comparing "
        "runs: [chaos.md](chaos.md). Results: `benches/results/chaos.md`, "
        "reproduced here."
    )
    s.append("")
    if not os.path.exists(path):
        return not_measured(s, "chaos.md", "python3 benches/chaos.py")
    body = read_text(path).strip().splitlines()
    if body and body[0].startswith("# "):
        body = body[1:]  # its own title; this section has one
    s.append(embed("\n".join(body)).strip())
    return "\n".join(s) + "\n"


def peer_section():
    d = load_json("peer_ratio.json")
    s = heading(
        "Against the NumPy peer",
        "`python3 benches/peer_ratio.py` runs `simulate` and the independent "
        "NumPy implementation of MODEL.md travel (`benches/peer/`, written from "
        "the contract alone) on the same terrain file over the same span, and "
        "compares their CPU seconds (getrusage of each child; roller-hil's "
        "fastest of several runs) and their seat histories. Results: "
        "`benches/results/peer_ratio.json`.",
    )
    if d is None:
        return not_measured(s, "peer_ratio.json", "python3 benches/peer_ratio.py")
    s.append(
        table(
            ["simulated", "roller-hil", "peer", "ratio", "seat agreement (nRMS, 5 s .. end)"],
            [[
                f"{sig(d['simulated_s'])} s",
                f"{sig(d['roller_hil_cpu_s'])} CPU-s",
                f"{sig(d['peer_cpu_s'])} CPU-s",
                f"{d['ratio']:.0f}×",
                f"{d['seat_nrms_difference_5s_to_end']:.1e}",
            ]],
        )
    )
    return "\n".join(s) + "\n"


def study_section():
    files = sorted(glob.glob(os.path.join(RESULTS, "study-*.md")))
    s = ["## Mount study", ""]
    s.append(
        "`roller-hil study --scenario S --seeds 16` runs rubber (R), hydraulic "
        "(H) and pneumatic (P) mounts on 16 terrains (the three mounts of a seed "
        "share its road), analyses the last 50 s and compares with the paper "
        "(`rig/paper_results.toml`). Each cell is the ensemble mean with its "
        "95 % interval; mount-to-mount changes are paired per seed. How to read "
        "it: [`study`](commands.md#study). Results: "
        "`benches/results/study-*-seeds16.md` (the `study.md` that `study` "
        "writes), reproduced here."
    )
    s.append("")
    if not files:
        return not_measured(s, "study-*.md", "roller-hil study --scenario travel --seeds 16")
    for f in files:
        name = os.path.basename(f)[len("study-"):-len(".md")]
        m = re.fullmatch(r"(.+)-seeds(\d+)", name)
        s.append(f"### {m.group(1)}, {m.group(2)} seeds" if m else f"### {name}")
        s.append("")
        s.append(embed(read_text(f)).strip())
        s.append("")
    return "\n".join(s)


def document():
    parts = [
        "<!-- Generated by `python3 tools/bench-doc.py` from benches/results/. Do not edit by hand. -->",
        "",
        "# Benchmarks",
        "",
        "**Generated by `python3 tools/bench-doc.py` from `benches/results/`; do "
        "not edit by hand.** To update: re-run a benchmark (it rewrites its file "
        "in `benches/results/`), then `python3 tools/bench-doc.py`.",
        "",
        "Back to the [README](../README.md). The figures were measured on this "
        "project's 2-core build machine, a shared VM (Intel Xeon or AMD EPYC: each section names the CPU its run had), unless a section "
        "says otherwise. Runs before 2026-12-26 name no CPU family; the host of "
        "the last of them had AVX-512 (Zen 4). One VM of the same name was a Zen 3 "
        "(family 25, model 1) host, where the same build ran "
        "the travel tick at 3.7-7 µs and no wake-up got faster with "
        "`cpu_dma_latency` (no haltpoll): issue 13's before and after on it, "
        "measured in one session, are in "
        "[`benches/results/ab-af633e1-e4648ff.zen3/`](../benches/results/ab-af633e1-e4648ff.zen3/README.md).",
        "",
        table(
            ["section", "command", "results file"],
            [
                ["[Tick cost](#tick-cost)", "`cargo bench --bench tick`", "`tick.json`"],
                ["[Instructions per tick](#instructions-per-tick)", "`python3 benches/instructions.py`", "`instructions.json`"],
                ["[Loop timing](#loop-timing)", "`cargo bench --bench loop`", "`loop.json`"],
                ["[Transport](#transport)", "`cargo bench --bench transport`", "`transport.json`"],
                ["[Against the NumPy peer](#against-the-numpy-peer)", "`python3 benches/peer_ratio.py`", "`peer_ratio.json`"],
                ["[Chaos](#chaos)", "`python3 benches/chaos.py`", "`chaos.md`"],
                ["[Mount study](#mount-study)", "`roller-hil study --seeds 16`", "`study-*-seeds16.md`"],
            ],
        ),
        "",
        tick_section(),
        instructions_section(),
        loop_section(),
        transport_section(),
        peer_section(),
        chaos_section(),
        study_section(),
    ]
    text = "\n".join(parts)
    return text.rstrip() + "\n"


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="exit 1 if the file is out of date; write nothing")
    ap.add_argument("--out", default=OUT, help="where to write (default docs/benchmarks.md)")
    a = ap.parse_args()
    text = document()
    # A literal without its f prefix leaves the template in the document
    # (fc6b86a shipped "Over {group(it.get('ticks', 0))} ticks").
    unfilled = re.findall(r"\{[A-Za-z_][A-Za-z0-9_.]*(?:\(|\[|\})", text)
    if unfilled:
        print(f"bench-doc: unfilled template fields in the document: {unfilled[:5]}", file=sys.stderr)
        return 1
    if a.check:
        old = read_text(a.out) if os.path.exists(a.out) else ""
        if old != text:
            print(f"{os.path.relpath(a.out, ROOT)} is out of date: run python3 tools/bench-doc.py", file=sys.stderr)
            return 1
        return 0
    with open(a.out, "w", encoding="utf-8") as f:
        f.write(text)
    print(f"wrote {os.path.relpath(a.out, ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
