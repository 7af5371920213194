"""The loop both simulated suites share: named conditions x seeds, one summary per condition."""
from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from typing import TypeVar

from vbi_ros.errors import UserError

Cond = TypeVar("Cond")
Result = TypeVar("Result")
Summ = TypeVar("Summ")


def run_conditions(table: Mapping[str, Cond], names: Iterable[str] | None, seeds: int, first_seed: int,
                   quick: bool, run_one: Callable[[Cond, int], Result],
                   summarise: Callable[[Cond, list[Result]], Summ], *, kind: str = "condition",
                   describe: Callable[[str, int, Result], str] | None = None,
                   progress: Callable[[str], None] | None = None) -> list[tuple[Summ, list[Result]]]:
    """Run ``run_one(condition, seed)`` for every named condition (default all of ``table``;
    ``quick``: those whose ``quick`` attribute is true) over seeds first_seed .. first_seed +
    seeds - 1, in that order; ``progress`` gets ``describe(name, seed, result)`` after each run.
    An unknown name is a :class:`UserError` naming the known ones."""
    if names is None:
        names = [n for n, c in table.items() if getattr(c, "quick", False) or not quick]
    out: list[tuple[Summ, list[Result]]] = []
    for name in names:
        if name not in table:
            raise UserError(f"unknown {kind} {name!r} (known: {', '.join(table)})")
        cond = table[name]
        results: list[Result] = []
        for seed in range(first_seed, first_seed + seeds):
            r = run_one(cond, seed)
            results.append(r)
            if progress is not None and describe is not None:
                progress(describe(name, seed, r))
        out.append((summarise(cond, results), results))
    return out


__all__ = ["run_conditions"]
