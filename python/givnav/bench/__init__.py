"""Benchmarks against named peers (`givnav bench`, `benches/`): the harness, the suites, and
the numpy reference filter one of them compares against. Not imported by the rest of givnav."""
