#!/usr/bin/env python3
"""Compares the 0-trial evaluations of pick's pretrained models episode by episode.

Each finetuning run evaluates its parent's weights before its first trial, so the utd-1 and utd-4
runs of one seed, in real time and in lockstep, are four evaluations of the same model at the same
36 starts. Reads only the ledger (results/ledger-absorbing/runs/RUN/episodes.jsonl): an episode is
"the same" in two evaluations when its start, length and return agree.

    python3 results/ablations/pick-evaluation-determinism/compare.py
"""
import json
import pathlib

LEDGER = pathlib.Path(__file__).resolve().parents[2] / "ledger-absorbing" / "runs"


def evaluation(run, trials=0):
    """{start: (return, length, success)} of the run's evaluation after `trials` trials."""
    out = {}
    with open(LEDGER / run / "episodes.jsonl") as f:
        for line in f:
            m = json.loads(line)["meta"]
            x = m.get("extra", {})
            if x.get("eval") and x.get("trials") == trials:
                out[x["eval_start"]] = (m["return"], m["length"], bool(m["success"]))
    return out


def same(a, b):
    return sum(1 for k in a if k in b and abs(a[k][0] - b[k][0]) < 1e-6 and a[k][1] == b[k][1])


def flips(base, other):
    """(successes `other` has that `base` lacks, successes it lacks that `base` has)."""
    gained = sum(1 for k in base if other[k][2] and not base[k][2])
    lost = sum(1 for k in base if base[k][2] and not other[k][2])
    return gained, lost


print("method seed | lockstep utd1 = lockstep utd4 | = real-time utd1 | = real-time utd4 "
      "| successes: lockstep, real-time utd1 (+/-), real-time utd4 (+/-)")
for method in ["ours", "tdmpc"]:
    for seed in [1, 2, 3]:
        stem = f"repro-pick-data-{method}-s{seed}-ft"
        lock, lock4 = evaluation(f"{stem}-lockstep"), evaluation(f"{stem}-utd4-lockstep")
        wall, wall4 = evaluation(stem), evaluation(f"{stem}-utd4")
        wins = sum(v[2] for v in lock.values())
        print(f"{method:5} {seed} | {same(lock, lock4):2} of {len(lock)} | {same(lock, wall):2} "
              f"| {same(lock, wall4):2} | {wins}, {flips(lock, wall)}, {flips(lock, wall4)}")
