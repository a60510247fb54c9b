"""The ``jppd`` command line: run | validate | plugins | bench | deploy | sim-serve | replay, plus subcommands from plugins.

A plugin adds a subcommand through the entry-point group ``jppd.commands`` (name -> a callable
``main(argv: list[str]) -> int``), e.g. ``jppd data`` and ``jppd train`` from ``jppd_joint``.

User errors (bad scenario, unknown component) print one line per problem and exit with code 2,
without a traceback (``--traceback`` shows it).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any, Callable, Sequence

from jppd_core import errors


def _cmd_run(args: argparse.Namespace) -> int:
    from jppd_core.outputs import OutputLock, ensure_writable_dir
    from jppd_core.registry import Registry
    from jppd_core.runner import run_scenario
    from jppd_core.streams import describe_episode_seeds
    from jppd_core.summary import format_summary_table

    if args.seed < 0:  # numpy would refuse it with a traceback mid-run
        raise errors.UserError(f"--seed: found {args.seed}; expected a suite seed >= 0 (episode seeds "
                               f"are episode_stride x seed + episode)")
    registry = Registry.load()
    note_third_party(registry)
    if args.planner:
        registry.info("planner", args.planner)  # unknown name: a clear error before any work
    scenario = run_scenario_file(args.scenario, args.set or (), args.planner)
    from jppd_core.loop import world_class

    world_class(scenario)  # the scenario's world engine is installed (else one line: what to install)
    out = Path(args.out) if args.out else None
    if out is None and (args.plot or args.record or args.mcap):  # the files need a home; say where
        out = Path("runs") / scenario.name
    cycle_log = mcap_logs(scenario, args.scenario, out) if args.mcap and out is not None else None
    if out is not None:  # before any episode: an unwritable folder would lose them all
        ensure_writable_dir(out, "--out" if args.out else "the default output folder")
    seeds = describe_episode_seeds([args.seed], args.episodes, [scenario.seeds.episode_stride])
    print(f"{scenario.name}: {args.episodes} episode(s), {seeds}, planner "
          f"{args.planner or scenario.stack.planner.type}", file=sys.stderr)
    lock = OutputLock(out, "jppd " + " ".join(getattr(args, "argv", None) or ["run", args.scenario])) if out else None
    try:  # one run per folder: two appending to one episodes.jsonl would interleave
        result = run_scenario(scenario, registry, args.episodes, args.seed, out, planner=args.planner,
                              record=args.record, plot=args.plot, trust_checkpoint=args.trust_checkpoint,
                              cycle_log=cycle_log)
    finally:
        if lock is not None:
            lock.release()
    print(format_summary_table(result.summary))
    if out is not None:
        print(f"results in {out}/ (episodes.jsonl, timings.jsonl, summary.json"
              f"{', PNGs' if args.plot else ''}{', .rrd recordings' if args.record else ''}"
              f"{', .mcap logs' if args.mcap else ''})")
    return 0


def mcap_logs(scenario: Any, scenario_file: str, out: Path) -> Callable[[int], Any]:
    """``jppd run --mcap``: episode seed -> the ``EpisodeMcapLog`` writing ``out/episode_SEED.mcap``.

    Raises:
        UserError: the [mcap] extra is not installed (checked here, before any episode).
    """
    import importlib.util

    from jppd_core.runner import episode_stem

    absent = [m for m in ("mcap", "rosbags") if importlib.util.find_spec(m) is None]
    if absent:
        raise errors.UserError(f"--mcap: needs the [mcap] extra, which is not installed (no module "
                               f"{', '.join(absent)}): pip install 'jppd[mcap]'")
    from jppd_core.deploy.mcap_log import EpisodeMcapLog

    return lambda seed: EpisodeMcapLog(out / f"{episode_stem(seed)}.mcap", scenario, scenario_file, seed)


def note_third_party(registry: Any) -> None:
    """Say on stderr which third-party plugins were loaded (they are named in run.json too)."""
    for name, info in registry.third_party().items():
        print(f"note: third-party plugin {name} loaded ({info['origin']}; provides "
              f"{', '.join(info['components']) or 'no component'})", file=sys.stderr)


def run_scenario_file(path: str, sets: Sequence[str], planner: str | None) -> Any:
    """The scenario ``jppd run`` plays: the file, ``--planner`` in place of its planner, then ``--set``.

    ``--planner NAME`` naming another planner than the file's replaces the file's
    ``stack.planner`` (type and params: those belong to the other planner, and a note says which
    were dropped) before the ``--set`` items apply, so ``--set stack.planner.params.*`` reach NAME
    and are validated against it when the stack is built.

    Raises:
        ConfigError: the file or an override is wrong, or ``--set stack.planner.type`` names
            another planner than ``--planner``.
    """
    from jppd_core.scenario_loading import load_scenario

    sets = list(sets)
    scenario = load_scenario(path, sets)
    if not planner or scenario.stack.planner.type == planner:
        return scenario
    # flow YAML: the registry has checked the name, so it is a plain lowercase identifier
    chosen = load_scenario(path, [f"stack.planner={{type: {planner}}}", *sets])
    if chosen.stack.planner.type != planner:
        raise errors.ConfigError(
            f"{path}: --planner {planner} and --set stack.planner.type={chosen.stack.planner.type}: "
            "found two planners; expected one (drop one of them)")
    dropped = sorted(set(scenario.stack.planner.params) - set(chosen.stack.planner.params))
    if dropped:
        print(f"note: --planner {planner} replaces the scenario's planner {scenario.stack.planner.type}; "
              f"its params {', '.join(dropped)} are not applied", file=sys.stderr)
    return chosen


def _cmd_validate(args: argparse.Namespace) -> int:
    from jppd_core.scenario_loading import main_validate

    sets = [item for value in (args.set or ()) for item in ("--set", value)]
    return main_validate([*sets, *(["--traceback"] if args.traceback else []), "--", *args.files])


def _cmd_plugins(args: argparse.Namespace) -> int:
    from jppd_core.interfaces import COMPONENT_KINDS
    from jppd_core.registry import Registry

    registry = Registry.load()
    listing = {kind: {name: registry.providers(kind)[name] for name in registry.names(kind)} for kind in COMPONENT_KINDS}
    if args.json:
        print(json.dumps({"components": listing, "failed": registry.failed}, indent=2, sort_keys=True))
        return 0
    for kind in COMPONENT_KINDS:
        print(f"{kind}:")
        for name, provider in listing[kind].items():
            info = registry.info(kind, name)
            print(f"  {name:24s} {provider:20s} {info.description}")
    for name, why in registry.failed.items():
        print(f"failed to load plugin {name}: {why}", file=sys.stderr)
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    from jppd_core.bench import main_bench

    return main_bench(args)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="jppd", description="Robot navigation in shared spaces: simulate, plan, evaluate.")
    parser.add_argument("--traceback", action="store_true", help="show the full traceback of user errors")
    sub = parser.add_subparsers(dest="command", required=True)

    run = sub.add_parser("run", help="run a scenario in closed loop and write its metrics")
    run.add_argument("scenario", help="scenario YAML file")
    run.add_argument("--episodes", type=int, default=1, help="number of episodes (default 1)")
    run.add_argument("--seed", type=int, default=0, help="suite seed s: episode seeds are 200 s + e (default 0)")
    run.add_argument("--planner", help="planner name, replacing the scenario's stack.planner")
    run.add_argument("--out", help="output directory for episodes.jsonl, timings.jsonl, summary.json")
    run.add_argument("--record", action="store_true", help="write a rerun .rrd per episode (no network; to --out, default runs/SCENARIO)")
    run.add_argument("--trust-checkpoint", action="store_true",
                     help="load checkpoints that have no recorded sha256 (said on stderr, logged in run.json)")
    run.add_argument("--plot", action="store_true", help="write a PNG per episode (to --out, default runs/SCENARIO)")
    run.add_argument("--mcap", action="store_true",
                     help="write an MCAP log per episode, every cycle as jppd deploy --log writes it (ROS 2 "
                          "messages; needs jppd[mcap]; to --out, default runs/SCENARIO)")
    run.add_argument("--set", action="append", metavar="KEY=VALUE",
                     help="override a scenario key, e.g. participants.scripted.count=16 (repeatable)")
    run.set_defaults(func=_cmd_run)

    val = sub.add_parser("validate", help="check scenario files; exit 2 with one line per problem")
    val.add_argument("files", nargs="+")
    val.add_argument("--set", action="append", metavar="KEY=VALUE",
                     help="override a key in every file before checking it (repeatable), as for jppd run")
    val.set_defaults(func=_cmd_validate)

    plugins = sub.add_parser("plugins", help="list registered components by kind with their provider")
    plugins.add_argument("--json", action="store_true")
    plugins.set_defaults(func=_cmd_plugins)

    bench = sub.add_parser("bench", help="paired benchmark of methods over a suite; resumable")
    bench.add_argument("suite", help="suite YAML file (scenarios/suites/*.yaml)")
    bench.add_argument("--methods", help="comma-separated planner[+filter] names, e.g. straight,orca,orca+cbf_qp, "
                       "or declared variants (default: the suite's list)")
    bench.add_argument("--variant", action="append", metavar="NAME=JSON",
                       help="a variant: NAME='{\"planner\": \"jppd\", \"params\": {...}, \"filter\": \"cbf_qp\"}' "
                       "(keys planner, params, filter, filter_params, tracker, tracker_params); run after "
                       "--methods unless listed there (repeatable)")
    bench.add_argument("--tuning", action="store_true",
                       help="a tuning run: refuse suite seeds that reach evaluation episode seeds (0-999)")
    bench.add_argument("--reference", help="reference method of the paired comparisons (default: the suite's)")
    bench.add_argument("--seeds", help="suite seeds: a count (5 = 0-4), a list (0,2; one seed: 4,) or a range (0-4)")
    bench.add_argument("--episodes", type=int, help="episodes per family and seed")
    bench.add_argument("--protocol", choices=("suite", "quick", "full"), default="suite",
                       help="suite: the file's seeds/episodes; quick: 1 x 50; full: 5 x 200 (default suite)")
    bench.add_argument("--workers", type=int, default=1, help="parallel workers (default 1)")
    bench.add_argument("--executor", choices=("local", "ray"), default="local",
                       help="local process pool (default) or ray")
    bench.add_argument("--ray-address", help="with --executor ray: an existing cluster's address "
                       "(default: start a local instance in a private network namespace, loopback only)")
    bench.add_argument("--out", help="output directory (default runs/SUITE_NAME); rerun to resume")
    bench.add_argument("--n-boot", type=int, default=2000, help="bootstrap resamples (default 2000)")
    bench.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    bench.add_argument("--summarize-only", action="store_true",
                       help="run nothing; summarise the episodes already in --out")
    bench.set_defaults(func=_cmd_bench)

    from jppd_core.deploy.cli import add_parsers  # deploy | sim-serve | replay (docs/deploy.md)

    add_parsers(sub)
    return parser


BUILTIN_COMMANDS = ("run", "validate", "plugins", "bench", "deploy", "sim-serve", "replay")


def plugin_commands() -> dict[str, object]:
    """Subcommand name -> entry point of the ``jppd.commands`` group (loaded only when used)."""
    from importlib.metadata import entry_points

    return {ep.name: ep for ep in entry_points(group="jppd.commands")}


def _run_plugin_command(name: str, entry: object, argv: list[str], show_traceback: bool) -> int:
    from jppd_core.registry import missing_extra

    dist = getattr(entry, "dist", None)
    package = str(getattr(entry, "value", "")).split(".")[0].split(":")[0]
    prefer = package.removeprefix("jppd_")  # jppd_joint.training.cli -> the [joint] extra
    try:
        func = entry.load()  # type: ignore[attr-defined]
    except ImportError as exc:
        extra = missing_extra(exc, dist, prefer)
        print(f"jppd {name}: " + (extra or f"the plugin providing this command failed to import: {exc}"),
              file=sys.stderr)
        return 2

    def call() -> int:
        try:
            return int(func(argv) or 0)
        except ImportError as exc:  # a heavy dependency imported when the command needs it
            extra = missing_extra(exc, dist, prefer)
            if extra is None or show_traceback:
                raise
            raise errors.UserError(f"jppd {name}: {extra}") from exc

    return _guarded(call, show_traceback)


def _guarded(call, show_traceback: bool) -> int:
    """Run a command: user errors print one line per problem (exit 2), Ctrl-C exits 130."""
    try:
        return int(call() or 0)
    except errors.UserError as exc:
        if show_traceback:
            raise
        for line in exc.lines:
            print(line, file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    show_traceback = "--traceback" in argv[:1]
    rest = argv[1:] if show_traceback else argv
    extra = plugin_commands()
    if rest and rest[0] in extra and rest[0] not in BUILTIN_COMMANDS:
        return _run_plugin_command(rest[0], extra[rest[0]], rest[1:], show_traceback)
    parser = build_parser()
    if extra:
        parser.epilog = "commands from plugins: " + ", ".join(sorted(extra))
    args = parser.parse_args(argv)
    args.argv = argv  # what a command that re-executes itself passes on
    if getattr(args, "episodes", 1) is not None and getattr(args, "episodes", 1) < 1:
        print(f"jppd {args.command}: --episodes: expected a positive integer", file=sys.stderr)
        return 2
    return _guarded(lambda: args.func(args), args.traceback)


if __name__ == "__main__":
    sys.exit(main())
