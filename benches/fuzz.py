"""The long damaged-input campaign over every reader (see givnav/bench/fuzz.py):

    python benches/fuzz.py [CASES_PER_READER] [--seed N] [--data ../shared/data]

Prints a table of cases, files read (what was intact kept), GivnavErrors and findings per
reader, then every finding (mutations applied, what happened). Exit status 1 on a finding."""
from __future__ import annotations

import sys
from pathlib import Path


def main(argv) -> int:
    from givnav.bench.fuzz import campaign, readers

    n = int(next((a for a in argv if a.isdigit()), 200))
    seed = int(argv[argv.index("--seed") + 1]) if "--seed" in argv else 0
    data = Path(argv[argv.index("--data") + 1]) if "--data" in argv else Path(__file__).resolve().parents[1].parent / "shared" / "data"
    rs = readers(data if data.exists() else None)
    print(f"{len(rs)} readers, {n} cases each, seed {seed}, data {data if data.exists() else 'absent (own writers only)'}",
          file=sys.stderr)
    res = campaign(rs, n, seed, progress=lambda name, t, s: print(f"  {name}: {t.as_dict()} ({s:.1f} s)", file=sys.stderr))
    print("| reader | cases | read | GivnavError | findings |\n|---|---|---|---|---|")
    for name, t in res.items():
        d = t.as_dict()
        print(f"| {name} | {d['cases']} | {d['read']} | {d['givnav_error']} | {d['findings']} |")
    total = sum(t.cases for t in res.values())
    bad = [(name, f) for name, t in res.items() for f in t.findings]
    print(f"\n{total} cases, {len(bad)} findings")
    for name, (muts, detail) in bad:
        print(f"- {name} [{', '.join(muts)}]: {detail}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
