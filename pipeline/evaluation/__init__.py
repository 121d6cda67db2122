"""Evaluation: random scene suites, every method on every scene (``ppc compare``), the figures of
a run, and the benchmarks behind ``ppc bench motion|perception|pipeline``. Import the module you
need (each loads matplotlib or the nodes only when used)."""

__all__: list[str] = []
