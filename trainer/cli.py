"""The ``dojo`` command: one entry point, a subcommand per job."""

from __future__ import annotations

import argparse
import importlib.metadata
import sys
import warnings
from collections.abc import Sequence
from typing import TextIO

from trainer.arg_types import add_error_model_flag, seed_list
from trainer.commands import bench as commands_bench
from trainer.commands import calibrate as commands_calibrate
from trainer.commands import reconstruct as commands_reconstruct
from trainer.commands import studio as commands_studio
from trainer.commands.demo import run_demo
from trainer.commands.node import add_bench_network, add_node_command, add_studio_network_commands
from trainer.commands.score import add_bench_scoring, add_eval_scoring, add_score_commands
from trainer.errors import call_command
from trainer.extras import DISTRIBUTION


def package_version() -> str:
    """The installed package's version, from its metadata (pyproject.toml's ``version``)."""
    try:
        return importlib.metadata.version(DISTRIBUTION)
    except importlib.metadata.PackageNotFoundError:
        return "unknown (not installed as a package)"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="dojo",
        description="Dance and Taekwondo training with multi-sensor motion capture.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {package_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    demo = sub.add_parser(
        "demo",
        help="the main job end to end in the simulated studio: calibrate, two sessions, reports",
        description="Calibrate the simulated eight-sensor studio from its wand, run a complete "
        "Taekwondo session and a salsa session for simulated students (real recordings of "
        "other performers, captured through the simulated sensors, fused and scored live), "
        "then write the session reports, the students' progress pages and the instructor's "
        "dashboard, and print where they are. Needs no hardware, display or network; with a "
        "display it shows the window.",
    )
    demo.add_argument(
        "--out-dir",
        help="the folder for everything the demo writes: a new or empty folder (one holding "
        "anything is refused) (default: a new folder in the system's temp folder, kept and "
        "printed)",
    )
    demo.add_argument(
        "--headless", action="store_true", help="no window even where a display exists"
    )
    add_error_model_flag(demo)
    demo.set_defaults(func=run_demo)

    studio = sub.add_parser("studio", help="the simulated capture studio and its recordings")
    studio_sub = studio.add_subparsers(dest="studio_command", metavar="ACTION", required=True)
    commands_studio.add_studio_commands(studio_sub)
    add_studio_network_commands(studio_sub)

    commands_calibrate.add_calibrate_command(sub)
    commands_reconstruct.add_reconstruct_command(sub)
    add_node_command(sub)
    from trainer.commands.doctor import add_doctor_command

    add_doctor_command(sub)
    add_library_commands(sub)
    add_score_commands(sub)
    from trainer.commands.report import add_report_commands  # report, progress, dashboard

    add_report_commands(sub)
    from trainer.commands.train import add_train_commands

    add_train_commands(sub)
    from trainer.commands.imu import add_imu_commands

    add_imu_commands(sub)

    bench = sub.add_parser("bench", help="speed benchmarks that print figures")
    bench_sub = bench.add_subparsers(dest="bench_command", metavar="WHAT", required=True)
    commands_bench.add_bench_commands(bench_sub)
    add_bench_scoring(bench_sub)
    from trainer.bench.live import add_bench_live

    add_bench_live(bench_sub)
    add_bench_network(bench_sub)
    evaluate = sub.add_parser("eval", help="evaluations on the simulated studio, against the truth")
    eval_sub = evaluate.add_subparsers(dest="eval_command", metavar="WHAT", required=True)
    add_eval_commands(eval_sub)
    from trainer.commands.completion import add_completion_command

    add_completion_command(sub, parser)  # last: the script covers every command above
    return parser


def add_library_commands(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """``dojo expert ...`` (the clip library) and ``dojo content ...`` (routines, programs)."""
    from trainer.commands.content import add_content_commands
    from trainer.commands.expert import add_expert_commands
    from trainer.commands.expert_view import add_expert_show_export

    add_expert_show_export(add_expert_commands(sub))
    add_content_commands(sub)


def add_eval_commands(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    from trainer.evals.accuracy import add_eval_accuracy
    from trainer.evals.calibration import run_eval_calibration

    add_eval_accuracy(sub)
    add_eval_scoring(sub)
    from trainer.evals.imu import add_eval_imu

    add_eval_imu(sub)
    cal = sub.add_parser(
        "calibration",
        help="calibrate simulated studios from the wand and compare with the true poses",
        description="Simulate the wand phase (no files), calibrate from depth alone, and "
        "print each sensor's rotation and translation error against the truth, median and "
        "worst over the seeds.",
    )
    cal.add_argument(
        "--layout",
        default="both",
        choices=("four", "eight", "both"),
        help="studio layout(s) to evaluate (default both)",
    )
    cal.add_argument(
        "--seeds",
        type=seed_list,
        default=[0, 1, 2],
        help="comma-separated seeds, each 0 or more (default 0,1,2)",
    )
    cal.add_argument("--icp", action="store_true", help="also refine with ICP on the T-pose")
    cal.add_argument(
        "--from-body",
        action="store_true",
        help="also calibrate from the body alone (a minute of the salsa and a PRECOG take, "
        "no wand) and report its pose and time-offset errors beside the wand's",
    )
    cal.add_argument(
        "--body-floor",
        default=None,
        choices=("depth", "feet"),
        help="with --from-body: level each sensor on the floor its empty-room depth frame "
        "shows (default, as a recording with depth has it), or place the floor from the "
        "feet alone (as imported body-tracking files, which have no depth, must)",
    )
    add_error_model_flag(cal)
    cal.add_argument("--json", action="store_true", help="print JSON instead of text")
    cal.set_defaults(func=run_eval_calibration)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    return call_command(args)


def _show_warning(
    message: Warning | str,
    category: type[Warning],
    filename: str,
    lineno: int,
    file: TextIO | None = None,
    line: str | None = None,
) -> None:
    """A warning as one line for the user (Python's default shows our source line)."""
    print(f"dojo: warning: {message}", file=sys.stderr if file is None else file)


def run() -> int:
    """The ``dojo`` command: :func:`main` with warnings shown as ``dojo: warning: ...``."""
    warnings.showwarning = _show_warning
    return main()


if __name__ == "__main__":
    sys.exit(run())
