"""Time DAQP and quadprog on the QP problem files of `tools qp bench`,
interleaved with our bench in the same run, and print medians and ratios.

The machine's speed drifts, so each round times every peer on every
problem and then runs `tools qp bench --json` once; per problem the figure
of a solver is the median over rounds of its per-round medians, and each
ratio is ours / peer from the same round (median over rounds, with its
range). Run through peers.sh, which makes the venv.

Peers, each called the way a user calls it from Python (setup included,
numpy arrays prepared beforehand):
* daqp      - `daqp.solve` on the rows as given (one-sided, like ours);
* daqp_bnd  - `daqp.solve` with DAQP's own form: single-variable rows as
              simple bounds, a row and its negation as one two-sided row;
* daqp_warm - a `daqp.Model` set up on the 1 % perturbed problem, then
              `update(f, bupper, blower)` + `solve()` (DAQP's hot start),
              against our `as_warm_ns`;
* quadprog  - Goldfarb-Idnani `solve_qp` (needs a positive definite P).
"""

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

import daqp
import numpy as np
import quadprog

INF = 1e30
EQUALITY = 5  # DAQP sense: active + immutable


def load(path):
    d = json.loads(Path(path).read_text())
    n, m, p = d["n"], d["m"], d["p"]
    arr = lambda k, r: np.array(d[k], dtype=np.float64).reshape(r, n) if r else np.zeros((0, n))
    return {
        "name": d.get("name", Path(path).stem),
        "P": arr("P", n), "q": np.array(d["q"], dtype=np.float64), "r": d.get("r", 0.0) or 0.0,
        "G": arr("G", m), "h": np.array(d["h"], dtype=np.float64),
        "A": arr("A", p), "b": np.array(d["b"], dtype=np.float64),
        "objective": d.get("objective"),
    }


def perturbed(pr):
    """+-1 % on q and h, the same xorshift stream as `tools qp bench`."""
    state = 0x2545F4914F6CDD1D
    mask = (1 << 64) - 1
    out = dict(pr)
    q, h = pr["q"].copy(), pr["h"].copy()
    for vec in (q, h):
        for i in range(len(vec)):
            state ^= (state << 13) & mask
            state ^= state >> 7
            state ^= (state << 17) & mask
            u = (state >> 11) / float(1 << 53) * 2.0 - 1.0
            vec[i] *= 1.0 + 0.01 * u
    out["q"], out["h"] = q, h
    return out


def daqp_rows(pr):
    """One-sided rows as given: [G; A] x <= [h; b], equalities flagged."""
    m, p = len(pr["h"]), len(pr["b"])
    A = np.ascontiguousarray(np.vstack([pr["G"], pr["A"]]))
    bu = np.concatenate([pr["h"], pr["b"]])
    bl = np.concatenate([np.full(m, -INF), pr["b"]])
    sense = np.array([0] * m + [EQUALITY] * p, dtype=np.intc)
    return A, bu, bl, sense


def daqp_native(pr):
    """Simple bounds for single-variable rows, two-sided rows for mirrored
    pairs: the same feasible set in DAQP's own form."""
    G, h = pr["G"], pr["h"]
    n = G.shape[1]
    lo, up = np.full(n, -INF), np.full(n, INF)
    general = []
    for i in range(G.shape[0]):
        nz = np.flatnonzero(G[i])
        if len(nz) == 1:
            j, c = nz[0], G[i, nz[0]]
            if c > 0:
                up[j] = min(up[j], h[i] / c)
            else:
                lo[j] = max(lo[j], h[i] / c)
        else:
            general.append(i)
    rows, bu, bl, used = [], [], [], set()
    for a in general:
        if a in used:
            continue
        used.add(a)
        mate = next((b for b in general if b not in used and np.array_equal(G[b], -G[a])), None)
        rows.append(G[a])
        bu.append(h[a])
        if mate is not None:
            used.add(mate)
            bl.append(-h[mate])
        else:
            bl.append(-INF)
    p = len(pr["b"])
    A = np.vstack([np.array(rows).reshape(len(rows), n), pr["A"]])
    bu = np.concatenate([up, bu, pr["b"]])
    bl = np.concatenate([lo, bl, pr["b"]])
    sense = np.array([0] * (n + len(rows)) + [EQUALITY] * p, dtype=np.intc)
    return np.ascontiguousarray(A), bu, bl, sense


def objective(pr, x):
    return 0.5 * x @ pr["P"] @ x + pr["q"] @ x + pr["r"]


def solved(pr, x):
    want = pr["objective"]
    if x is None or want is None or not np.all(np.isfinite(x)):
        return False
    scale = max(1.0, abs(want))
    viol = max(np.max(pr["G"] @ x - pr["h"], initial=0.0), np.max(np.abs(pr["A"] @ x - pr["b"]), initial=0.0))
    return abs(objective(pr, x) - want) <= 1e-6 * scale and viol <= 1e-6 * scale


def timed(repeat, f):
    times, out = [], None
    for _ in range(repeat):
        t = time.perf_counter_ns()
        out = f()
        times.append(time.perf_counter_ns() - t)
    return statistics.median(times), out


def time_peers(pr, repeat):
    H = np.ascontiguousarray(pr["P"])
    f = pr["q"].copy()
    res = {}
    for key, form in (("daqp", daqp_rows), ("daqp_bnd", daqp_native)):
        A, bu, bl, sense = form(pr)
        ns, out = timed(repeat, lambda: daqp.solve(H, f, A, bu, bl, sense))
        x, _, flag, _ = out
        res[key] = (ns, flag > 0 and solved(pr, np.asarray(x)))
    # DAQP hot start: set up on the perturbed data, then the real data.
    near = perturbed(pr)
    A, bu, bl, sense = daqp_rows(pr)
    _, nbu, nbl, _ = daqp_rows(near)
    fn = near["q"].copy()
    model = daqp.Model()
    times, ok = [], False
    for _ in range(repeat):
        model.setup(H, fn, A, nbu, nbl, sense)
        model.solve()
        t = time.perf_counter_ns()
        model.update(f=f, bupper=bu, blower=bl)
        x, _, flag, _ = model.solve()
        times.append(time.perf_counter_ns() - t)
        ok = flag > 0 and solved(pr, np.asarray(x))
    res["daqp_warm"] = (statistics.median(times), ok)
    # quadprog: min 1/2 x'Gx - a'x  s.t.  C'x >= b, the first meq equalities.
    C = np.ascontiguousarray(np.vstack([pr["A"], -pr["G"]]).T)
    b = np.concatenate([pr["b"], -pr["h"]])
    meq = len(pr["b"])

    def qp():
        try:
            return quadprog.solve_qp(H, -f, C, b, meq)[0]
        except ValueError:  # "matrix G is not positive definite", infeasible
            return None

    ns, x = timed(repeat, qp)
    res["quadprog"] = (ns, solved(pr, x))
    return res


def ours(tools, d, repeat):
    out = subprocess.run([tools, "qp", "bench", str(d), "--json", "--repeat", str(repeat)],
                         check=True, capture_output=True, text=True).stdout
    return {p["name"]: p for p in json.loads(out)["problems"]}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dir", required=True)
    ap.add_argument("--tools", required=True, help="the `tools` binary")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--repeat", type=int, default=51)
    ap.add_argument("--json", help="also write the figures here")
    a = ap.parse_args()
    if a.rounds < 1 or a.repeat < 1:
        sys.exit("--rounds and --repeat must be at least 1")
    files = sorted(Path(a.dir).glob("*.json"))
    if not files:
        sys.exit(f"{a.dir}: no *.json problem files")
    probs = [load(f) for f in files]
    rounds = []
    for k in range(a.rounds):
        print(f"round {k + 1}/{a.rounds}: peers ...", file=sys.stderr)
        peers = {pr["name"]: time_peers(pr, a.repeat) for pr in probs}
        print(f"round {k + 1}/{a.rounds}: tools qp bench ...", file=sys.stderr)
        rounds.append((peers, ours(a.tools, a.dir, a.repeat)))
    med = statistics.median
    rows = []
    for pr in probs:
        nm = pr["name"]
        us = [o[nm] for _, o in rounds]
        pe = [p[nm] for p, _ in rounds]
        # Our fastest cold form: Const where the sizes have one.
        best = [u["as_const_ns"] if u["as_const_ns"] is not None else u["as_cold_ns"] for u in us]
        row = {
            "name": nm,
            "as_solved": all(u["as_solved"] for u in us),
            "as_cold_ns": med(u["as_cold_ns"] for u in us),
            "as_const_ns": med(u["as_const_ns"] for u in us) if us[0]["as_const_ns"] is not None else None,
            "as_warm_ns": med(u["as_warm_ns"] for u in us),
            "as_iterations_cold": us[0]["as_iterations_cold"],
            "as_iterations_warm": us[0]["as_iterations_warm"],
            "ipm_cold_ns": med((u["ours_const_ns"] or u["ours_cold_ns"]) for u in us),
        }
        for key in ("daqp", "daqp_bnd", "daqp_warm", "quadprog"):
            row[f"{key}_ns"] = med(p[key][0] for p in pe)
            row[f"{key}_solved"] = all(p[key][1] for p in pe)
        for key in ("daqp", "daqp_bnd", "quadprog"):
            r = [b / p[key][0] for b, p in zip(best, pe)]
            row[f"ratio_ours_over_{key}"] = med(r)
            row[f"ratio_ours_over_{key}_range"] = [min(r), max(r)]
        r = [u["as_warm_ns"] / p["daqp_warm"][0] for u, p in zip(us, pe)]
        row["ratio_warm_over_daqp_warm"] = med(r)
        rows.append(row)
    print(f"{len(probs)} problems from {a.dir}; {a.rounds} interleaved rounds, "
          f"median of {a.repeat} solves each (us); ours = active set, Const where available")
    hdr = ("problem", "ok", "ours", "daqp", "ok", "/daqp", "daqp_bnd", "/bnd", "quadprog", "ok", "/qp",
           "warm", "d.warm", "/d.warm", "it c/w")
    print("{:10} {:>3} {:>8} | {:>8} {:>3} {:>6} | {:>8} {:>6} | {:>8} {:>3} {:>6} | {:>7} {:>7} {:>7} | {:>7}".format(*hdr))
    for r in rows:
        ours_best = r["as_const_ns"] if r["as_const_ns"] is not None else r["as_cold_ns"]
        print("{:10} {:>3} {:>8.1f} | {:>8.1f} {:>3} {:>5.2f}x | {:>8.1f} {:>5.2f}x | {:>8.1f} {:>3} {:>5.2f}x | {:>7.1f} {:>7.1f} {:>6.2f}x | {:>3}/{:<3}".format(
            r["name"], "yes" if r["as_solved"] else "NO", ours_best / 1e3,
            r["daqp_ns"] / 1e3, "yes" if r["daqp_solved"] else "NO", r["ratio_ours_over_daqp"],
            r["daqp_bnd_ns"] / 1e3, r["ratio_ours_over_daqp_bnd"],
            r["quadprog_ns"] / 1e3, "yes" if r["quadprog_solved"] else "NO", r["ratio_ours_over_quadprog"],
            r["as_warm_ns"] / 1e3, r["daqp_warm_ns"] / 1e3, r["ratio_warm_over_daqp_warm"],
            r["as_iterations_cold"], r["as_iterations_warm"]))
    print("family medians of ours / peer (same round):")
    fams = {"LIPMWALK": lambda n: n.startswith("LIPMWALK"), "WHLIPBAL": lambda n: n.startswith("WHLIPBAL")}
    fams["Maros-Meszaros"] = lambda n: not any(f(n) for f in list(fams.values())[:2])
    for fam, pick in fams.items():
        sel = [r for r in rows if pick(r["name"])]
        if sel:
            print("  {:15} n={:2}  /daqp {:.2f}x  /daqp_bnd {:.2f}x  /quadprog {:.2f}x  warm/daqp_warm {:.2f}x".format(
                fam, len(sel), med(r["ratio_ours_over_daqp"] for r in sel),
                med(r["ratio_ours_over_daqp_bnd"] for r in sel),
                med(r["ratio_ours_over_quadprog"] for r in sel),
                med(r["ratio_warm_over_daqp_warm"] for r in sel)))
    if a.json:
        Path(a.json).write_text(json.dumps({"rounds": a.rounds, "repeat": a.repeat, "problems": rows}, indent=1))


if __name__ == "__main__":
    main()
