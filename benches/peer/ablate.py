#!/usr/bin/env python3
"""Ablation: run the peer with one MODEL.md rule switched off, to show the size of a rule difference.
usage: ablate.py RULE TERRAIN MOUNT DURATION OUT [SCENARIO]"""
import sys, tomllib
sys.path.insert(0, __file__.rsplit("/", 1)[0])
import roller_peer as rp
rule, terr, mount, dur, out = sys.argv[1:6]
scen = sys.argv[6] if len(sys.argv) > 6 else "rig/scenarios/travel.toml"
rp.RULES[rule] = False
rig = tomllib.load(open("rig/xs120.toml", "rb")); sc = tomllib.load(open(scen, "rb"))
rp.Model(rig, sc, mount, terr).run(float(dur), out)
