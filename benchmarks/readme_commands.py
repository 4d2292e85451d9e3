#!/usr/bin/env python
"""Run the README's shell commands in order, in a fresh clone, as a new user would.

Result: printed (one line per command: status, seconds, the command), exit status 1 if any
command fails or leaves the clone's ``git status`` unclean (an output outside ``out/``).

Usage: python benchmarks/readme_commands.py [--repo .] [--workdir /tmp/readme_commands]
                                           [--list] [--with-make-test]

What it does: ``git clone`` of ``--repo``'s committed HEAD into ``WORKDIR/repo``, a symlink
``WORKDIR/shared`` to the real recordings (the README's ``../shared/data/real/`` paths), then
every command line of the README's shell blocks (fenced blocks without a language or with
``sh``/``bash``), in order, with the clone's own ``.venv`` first on ``PATH``. After each command
``git status --porcelain --ignored`` must show nothing new but ``out/``, ``.venv/`` and Python
caches. Per line: a trailing ``# comment`` is dropped, a commented-out line (``# handmodel fit
my_keypoints.trc ...``, a file the reader has to bring) is skipped, and ``[...]`` groups are
synopsis (optional arguments) and dropped. A ``csv`` block is a file the README names just
before it (``out/cohort.csv``) and is written there.

Skipped, and said so: ``make test`` (the whole suite, minutes; ``--with-make-test`` runs it),
the live viewer ``handmodel view`` without ``--html`` (a server that runs until Ctrl-C; the
tests start and stop it), a block that installs an optional extra (``pip install``, e.g. the
retarget extra's torch: GBs; ``--with-installs`` runs it), a block that needs a program not
installed here (the ROS 2 block: ``colcon``, ``ros2``), and the ``python`` blocks
(tests/test_readme.py runs those).
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"
FENCE = re.compile(r"^```(\w*)\s*$")
PROVIDED = {"cd", "source", "export", ".", "handmodel"}  # builtins; the clone's .venv
ALLOWED_IGNORED = ("out/", ".venv/", "__pycache__/", ".egg-info/", ".ruff_cache/")


@dataclass(frozen=True)
class Step:
    """One README command: a shell line to run, a file to write, or a line skipped (why)."""

    line: str
    kind: str  # "run", "write" or "skip"
    why: str = ""
    content: str = ""


def steps(readme: str, with_make_test: bool = False, with_installs: bool = False) -> list[Step]:
    """The README's shell commands in order (see the module docstring for the rules)."""
    out: list[Step] = []
    lines = readme.splitlines()
    i = 0
    while i < len(lines):
        m = FENCE.match(lines[i])
        if not m:
            i += 1
            continue
        lang, j = m.group(1), i + 1
        while j < len(lines) and not lines[j].startswith("```"):
            j += 1
        body = lines[i + 1 : j]
        if lang == "csv":
            before = "\n".join(lines[max(0, i - 4) : i])
            named = re.findall(r"`(out/[\w./-]+\.csv)`", before)
            if named:
                out.append(Step(named[-1], "write", content="\n".join(body) + "\n"))
        elif lang in ("", "sh", "bash"):
            block = [_step(raw, with_make_test) for raw in body]
            why = _block_skip(block, with_installs)
            out += [Step(s.line, "skip", why) if why and s.kind == "run" else s for s in block]
        i = j + 1
    return [s for s in out if s.line]


def _block_skip(block: list[Step], with_installs: bool) -> str:
    """Why a whole block is skipped: it installs an extra, or needs a program not installed."""
    lines = [s.line for s in block if s.kind == "run"]
    if not with_installs and any(re.search(r"\bpip install\b", c) for c in lines):
        return "installs an optional extra (--with-installs runs it)"
    programs = {p.split()[0] for c in lines for p in re.split(r"&&|\|\||;", c) if p.strip()}
    needed = {p for p in programs - PROVIDED if "/" not in p}  # .venv/bin/...: the clone's
    missing = sorted(p for p in needed if shutil.which(p) is None)
    return f"needs {', '.join(missing)}, not installed here" if missing else ""


def _step(raw: str, with_make_test: bool) -> Step:
    text = raw.strip()
    if text.startswith("#"):
        return Step(text, "skip", "commented out: the reader's own file or cluster")
    if not text:
        return Step("", "skip")
    command = re.sub(r"\s+#.*$", "", text)
    command = re.sub(r"\s+\[[^\]]*\]", "", command).strip()  # not ".[extra]"
    if command == "make test" and not with_make_test:
        return Step(command, "skip", "the whole test suite (--with-make-test runs it)")
    words = command.split()
    if words[:2] == ["handmodel", "view"] and "--html" not in words:
        return Step(command, "skip", "the live viewer serves until Ctrl-C")
    return Step(command, "run")


def _unclean(repo: Path, before: set[str]) -> list[str]:
    status = subprocess.run(
        ["git", "status", "--porcelain", "--ignored"],
        cwd=repo,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.splitlines()
    bad = []
    for entry in status:
        path = entry[3:]
        if entry in before or any(a in path for a in ALLOWED_IGNORED):
            continue
        bad.append(entry)
    return bad


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repo", type=Path, default=ROOT)
    ap.add_argument("--workdir", type=Path, default=Path("/tmp/readme_commands"))
    ap.add_argument("--list", action="store_true", help="print the steps, run nothing")
    ap.add_argument("--with-make-test", action="store_true")
    ap.add_argument("--with-installs", action="store_true", help="run pip install blocks too")
    ap.add_argument("--timeout-s", type=float, default=900.0, help="per command")
    args = ap.parse_args(argv)
    readme = (args.repo / "README.md").read_text(encoding="utf-8")
    plan = steps(readme, args.with_make_test, args.with_installs)
    if args.list:
        for s in plan:
            print(f"{s.kind:5s} {s.line}" + (f"   ({s.why})" if s.why else ""))
        return 0
    if args.workdir.exists():
        shutil.rmtree(args.workdir)
    args.workdir.mkdir(parents=True)
    repo = args.workdir / "repo"
    subprocess.run(["git", "clone", "--quiet", str(args.repo), str(repo)], check=True)
    if SHARED.exists():
        (args.workdir / "shared").symlink_to(SHARED)
    env = dict(os.environ, PATH=f"{repo / '.venv' / 'bin'}{os.pathsep}{os.environ['PATH']}")
    env.pop("VIRTUAL_ENV", None)
    before = set(_unclean(repo, set()))
    results = []
    for s in plan:
        if s.kind == "skip":
            print(f"SKIP        {s.line}   ({s.why})", flush=True)
            continue
        t0 = time.perf_counter()
        if s.kind == "write":
            target = repo / s.line
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_text(s.content, encoding="utf-8")
            rc, tail = 0, ""
        else:
            try:
                proc = subprocess.run(
                    s.line,
                    shell=True,
                    cwd=repo,
                    env=env,
                    capture_output=True,
                    text=True,
                    timeout=args.timeout_s,
                )
                rc, tail = proc.returncode, (proc.stderr.strip() or proc.stdout.strip())
            except subprocess.TimeoutExpired:
                rc, tail = -1, f"timed out after {args.timeout_s:.0f} s"
        dirty = _unclean(repo, before)
        ok = rc == 0 and not dirty
        results.append(ok)
        label = "ok  " if ok else f"FAIL rc={rc}"
        print(f"{label:11s} {time.perf_counter() - t0:6.1f} s  {s.line}", flush=True)
        if rc != 0:
            print("    " + "\n    ".join(tail.splitlines()[-5:]), flush=True)
        if dirty:
            print(f"    outside out/: {dirty}", flush=True)
            before |= set(dirty)
    files = sum(s.kind == "write" for s in plan)
    print(f"\n{sum(results)} of {len(results)} steps passed ({len(results) - files} commands, "
          f"{files} file written; {sum(s.kind == 'skip' for s in plan)} lines skipped); "
          f"clone in {repo}")  # fmt: skip
    return 0 if all(results) else 1


if __name__ == "__main__":
    sys.exit(main())
