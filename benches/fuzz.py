"""The long damaged-input campaign over every reader (see givnav/bench/fuzz.py):

    python benches/fuzz.py [CASES_PER_READER] [--seed N] [--data ../shared]

the same as ``python -m givnav.bench.fuzz``. Exit status 1 on a finding."""
from __future__ import annotations

if __name__ == "__main__":
    from givnav.bench.fuzz import main

    raise SystemExit(main())
