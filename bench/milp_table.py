"""The README's MILP tables, printed from the JSON files that ``bash bench/run_all.sh milp`` and
``milp-cuts`` write (``bench/results/milp_<name>.json``), so that no figure is copied by hand.

    python bench/milp_table.py            # both tables, Markdown
    python bench/milp_table.py --dir bench/results
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent

# (file name, row label): Tables II/III setting, then Table IV (R = 3400), then the travel-cut rows
FACTOR_ROWS = [
    ("best", "compact, SCIP, constructive warm start (reference configuration)"),
    ("paper", "paper formulation (iff binaries b_pqikl)"),
    ("highs", "HiGHS instead of SCIP"),
    ("cbc", "CBC instead of SCIP"),
    ("nowarm", "no warm start"),
    ("alg1", "with Algorithm 1 (communication fixings)"),
    ("alg2", "with Algorithm 2 (terrain fixings)"),
    ("cuts_best", "reference configuration + travel cuts (compact's default now)"),
    ("cuts_highs", "HiGHS + travel cuts"),
    ("cuts_cbc", "CBC + travel cuts"),
    ("cuts_nowarm", "travel cuts, no warm start"),
    ("cuts_alg1", "travel cuts + Algorithm 1"),
    ("cuts_alg2", "travel cuts + Algorithm 2"),
]
# (file, label, the R = 3500 solve whose J_chain the bound (46) starts from, epsilon_chain)
BOUND_ROWS = [
    ("nobound", "without the bound (46)", None, None),
    ("bound_eps1", "with (46), epsilon_chain = 1", "best", 1),
    ("bound_eps3", "with (46), epsilon_chain = 3", "best", 3),
    ("cuts_nobound", "travel cuts, without (46)", None, None),
    ("cuts_bound_eps1", "travel cuts, with (46), epsilon_chain = 1", "cuts_best", 1),
]
GAMMA_CHAIN = 60.0  # the paper scenario's gamma_chain (configs/paper.yaml), as bench/run_all.sh uses


def _load(d: Path, name: str) -> dict[str, Any] | None:
    p = d / f"milp_{name}.json"
    if not p.is_file():
        return None
    return json.loads(p.read_text(encoding="utf-8"))


def _num(x: Any, fmt: str = ".2f") -> str:
    return "-" if x is None else format(float(x), fmt)


def _gap(x: Any) -> str:
    return "-" if x is None else f"{100 * float(x):.1f}%"


def factor_table(d: Path) -> list[str]:
    out = [
        "| configuration (N = 100, R = 3500) | binaries (free) / rows | travel cuts | status | J | best bound | gap | time [s] | peak memory [MB] |",
        "|---|---:|---:|---|---:|---:|---:|---:|---:|",
    ]
    for name, label in FACTOR_ROWS:
        r = _load(d, name)
        if r is None:
            out.append(f"| {label} | not run | | | | | | | |")
            continue
        m, s = r["model"], r["solve"]
        out.append(
            f"| {label} | {m['binaries']:,} ({m['free_binaries']:,}) / {m['constraints']:,} | {m.get('travel_cuts', 0)} "
            f"| {s['status']} | {_num(s['objective'])} | {_num(s['bound'])} | {_gap(s['gap'])} "
            f"| {_num(s['solve_time_s'], '.0f')} | {_num(r['peak_rss_mb'], '.0f')} |"
        )
    return out


def bound_table(d: Path) -> list[str]:
    out = [
        "| R = 3400 (Table IV setting) | J_chain bound | status | J | J_chain | best bound | gap | time [s] |",
        "|---|---:|---|---:|---:|---:|---:|---:|",
    ]
    for name, label, ref, eps in BOUND_ROWS:
        r = _load(d, name)
        if r is None:
            out.append(f"| {label} | | not run | | | | | |")
            continue
        s = r["solve"]
        jc = (s.get("cost_terms") or {}).get("chain")
        bound46 = r["config"].get("j_chain_max")  # recorded by bench_milp.py since it exists
        if bound46 is None and ref is not None:  # older files: what bench/run_all.sh passed
            base = _load(d, ref)
            jc_ref = ((base or {}).get("solve", {}).get("cost_terms") or {}).get("chain")
            bound46 = None if jc_ref is None else jc_ref + GAMMA_CHAIN * eps
        out.append(
            f"| {label} | {_num(bound46, '.0f')} | {s['status']} | {_num(s['objective'])} | {_num(jc, '.0f')} "
            f"| {_num(s['bound'])} | {_gap(s['gap'])} | {_num(s['solve_time_s'], '.0f')} |"
        )
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dir", default=str(ROOT / "bench" / "results"))
    a = ap.parse_args(argv)
    d = Path(a.dir)
    if not d.is_dir():
        print(f"milp_table: no such folder {d}", file=sys.stderr)
        return 2
    print("\n".join(factor_table(d)))
    print()
    print("\n".join(bound_table(d)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
