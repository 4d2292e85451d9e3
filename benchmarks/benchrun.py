"""What the benchmarks that write a markdown result with its JSON beside it share.

Not a benchmark itself (it writes nothing of its own): the refusal to overwrite without
``--force``, the writing of the markdown and its JSON, and the pinning to one core, in one
place.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from handmodel.output import check_writable, write_atomic


def result_json(out: Path, force: bool) -> Path:
    """The JSON path beside the markdown ``out``; both must be writable (``--force``)."""
    json_path = out.with_suffix(".json")
    for p in (out, json_path):
        check_writable(p, force)
    return json_path


def write_results(out: Path, json_path: Path, text: str, data: dict, force: bool) -> int:
    """Write the markdown ``out`` and its JSON ``data`` (each atomically), print where; 0."""
    write_atomic(out, text, force=force)
    write_atomic(json_path, json.dumps(data, indent=2) + "\n", force=force)
    print(out)
    return 0


def write_cohort(args, json_path: Path, lines: list[str], rows: list, machine: str) -> int:
    """The end of a :func:`cohort_study`: its table ``lines`` (a blank line added) and its JSON
    (the machine, subjects, seed and ``rows``) written by :func:`write_results`."""
    data = {"machine": machine, "subjects": args.subjects, "seed": args.seed, "rows": rows}
    return write_results(args.out, json_path, "\n".join([*lines, ""]), data, args.force)


def pin_to_one_core() -> None:
    """Run this process on one core (the first it may use), where the OS allows it.

    Two benchmarks at once would both land on the first core and halve each other's speed:
    start the second under ``taskset -c 1``.
    """
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})


def start(ap, out: str, argv=None):
    """The start of a script once its own arguments are on ``ap``: ``--out`` (default
    ``out``) and ``--force`` added, the arguments parsed, the JSON path beside ``--out`` (both
    checked writable), the process pinned to one core; returns ``(args, json_path, load)``,
    the load average before the run. An existing result without ``--force`` is one line
    (exit 2), not a traceback."""
    from handmodel.errors import HandModelError

    ap.add_argument("--out", type=Path, default=Path(out))
    ap.add_argument("--force", action="store_true")
    args = ap.parse_args(argv)
    try:
        json_path = result_json(args.out, args.force)
    except HandModelError as exc:
        ap.error(str(exc))
    pin_to_one_core()
    return args, json_path, os.getloadavg()[0]


def cohort_study(doc: str, subjects: int, out: str, argv=None):
    """The start of a study of a simulated cohort (``--subjects``, ``--seed``, ``--out``,
    ``--force``, :func:`start`); returns ``(args, json_path, t0, load)``, the start time
    (``time.perf_counter``) and the load average before it."""
    import argparse
    import time

    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    ap.add_argument("--subjects", type=int, default=subjects)
    ap.add_argument("--seed", type=int, default=0)
    args, json_path, load = start(ap, out, argv)
    return args, json_path, time.perf_counter(), load


def machine() -> str:
    """The machine a result was measured on: architecture, cores, Python."""
    import platform

    return f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"


def signed(values) -> str:
    """Per-segment figures as a table cell: ``+0.13 / -0.02 / +0.25``."""
    return slashed(values, "+.2f")


def slashed(values, spec: str = ".2f") -> str:
    """Figures as one table cell, ``0.13 / 0.02 / 0.25`` (``spec`` their format)."""
    return " / ".join(f"{x:{spec}}" for x in values)
