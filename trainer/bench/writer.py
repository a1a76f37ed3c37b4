"""The benchmark document: each ``dojo bench NAME`` keeps its figures, with the command,
machine and date, in its own section of BENCHMARKS.md; and the options every benchmark
command shares.
"""

from __future__ import annotations

import argparse
import os
import platform
import shlex
import sys
import time
from collections.abc import Callable
from pathlib import Path

from capture.atomic import write_text_atomically


def add_bench_parser(
    sub: argparse._SubParsersAction[argparse.ArgumentParser],
    name: str,
    help_text: str,
    func: Callable[[argparse.Namespace], int],
) -> argparse.ArgumentParser:
    """A ``dojo bench NAME`` command with the options every benchmark shares."""
    parser = sub.add_parser(name, help=help_text)
    parser.add_argument(
        "--repeats", type=int, default=5, help="runs per figure; the median is kept"
    )
    parser.add_argument("--doc", default="BENCHMARKS.md", help="benchmark document to update")
    parser.add_argument(
        "--no-doc", action="store_true", help="print only; leave the document alone"
    )
    parser.set_defaults(func=func)
    return parser


def write_bench_section(doc: Path, name: str, title: str, text: str) -> None:
    """Record ``dojo bench NAME``'s figures, with the command, machine and date, in the doc."""
    machine = f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"
    body = (
        f"## {title} (`dojo bench {name}`)\n\n"
        f"Command: `{shlex.join(['dojo', *sys.argv[1:]])}`  \n"
        f"Machine: {machine}  \nDate: {time.strftime('%Y-%m-%d')}\n\n```\n{text}\n```"
    )
    update_doc(doc, body, section=f"bench {name}")
    print(f"updated {doc}", file=sys.stderr)


def update_doc(doc: Path, text: str, section: str = "bench studio") -> None:
    """Replace one command's section of the benchmark document (or append it)."""
    start, end = f"<!-- {section}: start -->", f"<!-- {section}: end -->"
    block = f"{start}\n{text}\n{end}"
    old = doc.read_text(encoding="utf-8") if doc.exists() else "# Benchmarks\n"
    if start in old and end in old:
        head, rest = old.split(start, 1)
        tail = rest.split(end, 1)[1]
        new = head + block + tail
    else:
        new = old.rstrip("\n") + "\n\n" + block + "\n"
    write_text_atomically(doc, new)
