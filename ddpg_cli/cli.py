"""`ddpg <command> [hydra overrides]`: each command is its own Hydra app.

    ddpg train env=cartpole_swingup          -> conf/train.yaml
    ddpg eval checkpoint=PATH episodes=10     -> conf/eval.yaml

Hydra's flags (--help, --cfg, --info, -m, -sc) work after the command; `ddpg -sc install=bash`
installs completion that knows the commands and completes each command's overrides.
"""

from __future__ import annotations

import math
import os
import re
import sys
from collections.abc import Callable
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")


def _train(cfg) -> float:
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    from ddpg_cli.population import is_population, train_population
    from ddpg_cli.runs import resume_config
    from ddpg_cli.train import pass_on_preemption, train

    def launch(cfg, run_dir: Path, resume: bool = False) -> float:
        return (train_population if is_population(cfg) else train)(cfg, run_dir, resume)

    if cfg.resume:
        cfg = resume_config(cfg, list(HydraConfig.get().overrides.task))
        value = launch(cfg, Path(cfg.resume), resume=True)
        pass_on_preemption()
        return value
    hydra_cfg = HydraConfig.get()
    if cfg.logger.wandb and cfg.logger.wandb_group is None and hydra_cfg.mode == RunMode.MULTIRUN:
        cfg.logger.wandb_group = str(hydra_cfg.sweep.dir)  # a -m sweep is one W&B group
    run_dir = _run_dir()
    value = _sweep_job(cfg, run_dir, launch) if _multirun() else launch(cfg, run_dir)
    pass_on_preemption()  # under SLURM: submitit requeues the job, which continues the run
    _stop_a_local_sweep_when_interrupted(hydra_cfg, run_dir)
    return value


def _sweep_job(cfg, run_dir: Path, launch: Callable) -> float:
    """A sweep job continues a run its directory already holds (a requeued SLURM job, the same
    sweep started again), returns a finished one's value without training it again, and
    otherwise trains afresh. A copy of a job still running elsewhere is refused by the run
    lock, before anything is touched."""
    from ddpg_cli.metrics import console
    from ddpg_cli.population import member_dirs
    from ddpg_cli.runs import what_a_sweep_job_finds

    found, fields = what_a_sweep_job_finds(run_dir, member_dirs(run_dir))
    if found == "done":
        key = "best_eval" if cfg.train.objective == "best" else "final_eval"
        value = fields.get(key, fields.get("mean_eval"))
        console.print(f"{run_dir} is already done ({fields.get('frames')} frames): not trained again")
        return math.nan if value is None else float(value)
    if found == "continue":
        at = f"frame {fields['frames']:,}" if fields.get("frames") else "its last checkpoint"
        console.print(f"{run_dir}: an earlier job stopped at {at} ({fields.get('status')}); continuing it")
        return launch(cfg, run_dir, resume=True)
    return launch(cfg, run_dir)


def _stop_a_local_sweep_when_interrupted(hydra_cfg, run_dir: Path) -> None:
    """A job stopped by a signal checkpoints and returns; in a sweep that runs its jobs in this
    process (Hydra's basic launcher) the signal meant the sweep, so the jobs after it are not
    started. (Launchers with processes of their own, joblib and SLURM, pass signals to them.)"""
    from ddpg_cli.runs import status_of

    basic = "BasicLauncher" in str(hydra_cfg.launcher.get("_target_", ""))
    if _multirun() and basic and status_of(run_dir) == "interrupted":
        from ddpg_cli.metrics import console

        console.print(
            f"the sweep stops with job {hydra_cfg.job.num} ({run_dir.name}): the jobs after it were "
            "not started; each job's directory resumes with ddpg train resume=DIR"
        )
        sys.exit(0)


def resume_args(args: list[str]) -> list[str]:
    """`resume=RUN_DIR`: check it is a run dir, then run Hydra in it without rewriting .hydra/."""
    from ddpg_cli.errors import UserError

    given = [a.split("=", 1)[1] for a in args if a.startswith("resume=")]
    if not given or not given[-1]:
        return args
    if any(a in ("-m", "--multirun") for a in args):
        raise UserError("resume= continues one run; it cannot be combined with -m")
    run_dir = Path(given[-1].strip("'\""))  # a sweep job's name holds '=' and ',': quote it
    if not (run_dir / ".hydra" / "config.yaml").is_file():
        raise UserError(f"resume={run_dir} is not a run directory (no .hydra/config.yaml)")
    from ddpg_cli.population import member_dirs

    missing = [d for d in member_dirs(run_dir) if not (d / "checkpoints" / "last.pt").is_file()]
    if missing:
        raise UserError(f"resume={run_dir} has no checkpoints/last.pt to continue from (in {missing[0]})")
    from ddpg_cli.runs import RunLock

    RunLock(run_dir).check()  # before Hydra opens the run's log: a live run is left alone
    quoted = "'" + str(run_dir).replace("\\", "\\\\").replace("'", "\\'") + "'"
    args = [f"resume={quoted}" if a.startswith("resume=") else a for a in args]
    extra = [f"hydra.run.dir={quoted}", "hydra.output_subdir=null"]
    keys = {a.split("=", 1)[0] for a in args}
    return [*args, *(e for e in extra if e.split("=", 1)[0] not in keys)]


def _eval(cfg) -> float:
    from ddpg_cli.evaluate import evaluate

    return evaluate(cfg, _run_dir())


def _plot(cfg) -> float:
    from ddpg_cli.plot import plot

    return plot(cfg)


def _summarize(cfg) -> float:
    from ddpg_cli.summarize import summarize

    return summarize(cfg)


COMMANDS: dict[str, tuple[Callable, str]] = {
    "train": (_train, "train DDPG (the paper's settings by default): ddpg train env=cartpole_swingup"),
    "eval": (_eval, "evaluate a checkpoint: ddpg eval checkpoint=PATH episodes=10 video=true"),
    "plot": (_plot, "curves and Table 1 scores of a sweep: ddpg plot DIR [group_by=variant]"),
    "summarize": (_summarize, "ranked table of a sweep's combinations: ddpg summarize DIR [by=...]"),
}

# Sweeper defaults that fit `ddpg train`'s return value (an eval return: higher is better;
# NaN for a failed or diverged job, which must not end the study). Added unless given.
SWEEPER_DEFAULTS = {
    "optuna": ["hydra.sweeper.direction=maximize", "hydra.sweeper.max_failure_rate=1.0"],
}


def with_sweeper_defaults(args: list[str]) -> list[str]:
    for i, arg in enumerate(args):
        if arg.startswith("hydra/sweeper="):
            extra = SWEEPER_DEFAULTS.get(arg.split("=", 1)[1], [])
            given = {a.split("=", 1)[0] for a in args}
            extra = [e for e in extra if e.split("=", 1)[0] not in given]
            return [*args[: i + 1], *extra, *args[i + 1 :]]  # next to it: before any --flag
    return args


# Keys that take a comma-separated list (Hydra would read `a,b` as a sweep): quoted for it.
LIST_KEYS = {"plot": ("group_by", "compare"), "summarize": ("by",)}


def quote_lists(command: str, args: list[str]) -> list[str]:
    out = []
    for arg in args:
        key, eq, value = arg.partition("=")
        if eq and key in LIST_KEYS.get(command, ()) and "," in value and value[:1] not in "'\"":
            arg = f"{key}='{value}'"
        out.append(arg)
    return out


# Commands whose first bare argument (no `=`, no leading `-`) is this key.
POSITIONAL = {"plot": "dir", "summarize": "dir"}

USAGE = """usage: ddpg <command> [hydra overrides and flags]

DDPG (Lillicrap et al., 2015) and its ablations, configured with Hydra.

commands:
{commands}

Each command takes Hydra overrides and flags, e.g.
  ddpg train env=pendulum seed=3 train.frames=50000
  ddpg train -m agent.tau=0.001,0.01 noise=ou,gaussian seed=0,1,2
  ddpg train --help            the command's config groups and options
  ddpg train --cfg job         the composed config, without running
  ddpg -sc install=bash        shell completion for every command
"""


def conf_dir() -> str:
    """The config tree: inside the installed package, else the source checkout's conf/."""
    here = Path(__file__).resolve().parent
    for candidate in (here / "conf", here.parent / "conf"):
        if (candidate / "train.yaml").is_file():
            return str(candidate)
    raise RuntimeError(f"ddpg's config tree (conf/) is missing beside {here}")


def _run_dir() -> Path:
    from hydra.core.hydra_config import HydraConfig

    return Path(HydraConfig.get().runtime.output_dir)


def _multirun() -> bool:
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    return HydraConfig.get().mode == RunMode.MULTIRUN


def _task(fn: Callable) -> Callable:
    """Run a command. Alone: a ddpg error is one line and its exit code. In a sweep any error
    fails only this job, which returns NaN (status.json says failed) and the sweep goes on."""

    def task(cfg) -> float:
        from ddpg_cli.errors import DdpgError, report

        try:
            return fn(cfg)
        except DdpgError as err:
            report(err)
            if _multirun():
                return math.nan
            sys.exit(err.exit_code)
        except KeyboardInterrupt:
            report(KeyboardInterrupt("interrupted twice: stopped at once, without a checkpoint"))
            sys.exit(130)
        except Exception as err:
            if not _multirun():
                raise
            report(err)
            return math.nan

    return task


def _closest_key(head: str) -> str:
    """ "; did you mean ..." for an unknown key (Hydra: "Key 'noize' not in 'TrainConfig'", or
    "Could not override 'noize'"), from the train schema's keys and groups; "" otherwise."""
    import difflib

    found = re.search(r"Key '([^']+)' (?:is )?not in|Could not override '([^']+)'", head)
    if not found:
        return ""
    key = found.group(1) or found.group(2)
    from ddpg_cli.config import TrainConfig, schema_fields

    groups = [p.name for p in Path(conf_dir()).iterdir() if p.is_dir()]
    known = {name for name, _, _ in schema_fields(TrainConfig)} | set(groups)
    if key in known:  # a real key that failed for another reason: nothing to suggest
        return ""
    close = difflib.get_close_matches(key, sorted(known), n=3, cutoff=0.6)
    return f"; did you mean {', '.join(close)}?" if close else ""


def compose_error_line(err: BaseException) -> str:
    """Hydra's multi-line compose error as one line: what failed, the choices, the cause."""
    lines = [ln.strip() for ln in str(err).splitlines() if ln.strip()]
    head = lines[0] if lines else type(err).__name__
    options = []
    if any(ln.startswith("Available options") for ln in lines):
        start = next(i for i, ln in enumerate(lines) if ln.startswith("Available options"))
        options = lines[start + 1 :]
        if "Config search path:" in options:
            options = options[: options.index("Config search path:")]
    from ddpg_cli.errors import first_line

    cause = err.__cause__
    text = head
    if options:
        text += "; choose one of: " + ", ".join(options)
    if cause is not None and str(cause).strip():
        text += f" ({first_line(cause)})"
    return text + _closest_key(head)


def check_composes(name: str, args: list[str]) -> None:
    """Compose a single run's config first (and, for train, type it: its range checks), so a
    bad override or value is one line and exit 2, with no run directory made."""
    if any(a.startswith("-") for a in args):  # --help, --cfg, -m ...: Hydra's own business
        return
    from hydra import compose, initialize_config_dir
    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    from ddpg_cli.config import register, register_resolvers
    from ddpg_cli.errors import UserError

    register()
    register_resolvers()
    overrides = [a for a in args if not a.startswith(("hydra.", "hydra/"))]
    try:
        with initialize_config_dir(config_dir=conf_dir(), version_base="1.3"):
            cfg = compose(config_name=name, overrides=overrides)
    except (HydraException, OmegaConfBaseException) as err:
        raise UserError(compose_error_line(err)) from None
    from omegaconf import OmegaConf

    missing = sorted(OmegaConf.missing_keys(cfg))
    if missing:
        example = f"ddpg {name} " + " ".join(f"{k}=..." for k in missing)
        raise UserError(f"missing required value(s): {', '.join(missing)} (e.g. {example})")
    if name == "train":  # a value out of range, here too: before Hydra composes it twice more
        from ddpg_cli.config import typed

        typed(cfg)


HELP_SCHEMAS = {
    "train": "TrainConfig",
    "eval": "EvalCommandConfig",
    "plot": "PlotCommandConfig",
    "summarize": "SummarizeCommandConfig",
}


def annotate_help(text: str, command: str) -> str:
    """Hydra's --help with each config key's meaning from the schema's docstrings beside it
    (`key: value  # what it is`)."""
    from ddpg_cli import config

    docs = config.key_docs(getattr(config, HELP_SCHEMAS[command]))
    lines: list[str] = []
    path: list[tuple[int, str]] = []  # (indent, key) of the enclosing YAML mappings
    in_config = False
    for line in text.splitlines():
        if line.startswith("== Config =="):
            in_config = True
        found = re.match(r"^( *)([A-Za-z_][\w]*):(.*)$", line) if in_config else None
        if found:
            indent = len(found.group(1))
            path = [(i, k) for i, k in path if i < indent]
            key = ".".join([k for _, k in path] + [found.group(2)])
            path.append((indent, found.group(2)))
            if key in docs and found.group(3).strip():
                doc = docs[key] if len(docs[key]) <= 100 else docs[key][:99].rstrip() + "…"
                line = f"{line}  # {doc}"
        lines.append(line)
    return "\n".join(lines) + "\n"


def run_command(name: str, args: list[str]) -> None:
    import hydra

    from ddpg_cli.config import register, register_resolvers

    register()
    register_resolvers()
    fn, _ = COMMANDS[name]
    app = hydra.main(version_base="1.3", config_path=conf_dir(), config_name=name)(_task(fn))
    sys.argv = [sys.argv[0], *args]
    from ddpg_cli.sweeps import SweepReport

    SweepReport.failed = []
    if "--help" in args or "-h" in args:
        import contextlib
        import io

        buffer = io.StringIO()
        with contextlib.redirect_stdout(buffer):
            try:
                app()
            except SystemExit:
                pass
        sys.stdout.write(annotate_help(buffer.getvalue(), name))
        return
    try:
        app()
    except ValueError as err:  # Hydra's own flag checks (e.g. -m with --cfg) raise these
        from ddpg_cli.errors import report

        if os.environ.get("HYDRA_FULL_ERROR") == "1":
            raise
        report(err)
        sys.exit(2)
    if SweepReport.failed:
        sys.exit(1)


def _complete(args: list[str]) -> None:
    """-sc install=SHELL / -sc query=SHELL with the command word taken out of COMP_LINE."""
    line = os.environ.get("COMP_LINE", "")
    words = line.split()
    if any(a.startswith("query") for a in args):
        typed_command = len(words) >= 2 and (words[1] in COMMANDS) and (line.endswith(" ") or len(words) > 2)
        if not typed_command:
            prefix = words[1] if len(words) >= 2 else ""
            print(" ".join(c for c in COMMANDS if c.startswith(prefix)))
            return
        head, command = words[0], words[1]
        rest = line.split(command, 1)[1]
        os.environ["COMP_LINE"] = head + rest
        if "COMP_POINT" in os.environ:
            point = int(os.environ["COMP_POINT"]) - (len(line) - len(head + rest))
            os.environ["COMP_POINT"] = str(max(point, 0))
        run_command(command, ["-sc", *args])
        return
    run_command("train", ["-sc", *args])


# Hydra's flags that take the next argument as their value (`--cfg job`, `-cn train`)
VALUE_FLAGS = frozenset(
    ("--cfg", "-c", "--package", "-p", "--config-path", "-cp", "--config-name", "-cn")
    + ("--config-dir", "-cd", "--info", "-i", "--experimental-rerun")
)


def more_directories(args: list[str]) -> list[str]:
    """The bare arguments after the first that name existing directories (`ddpg plot A B`),
    leaving out the values of Hydra's flags (`--cfg job` with a ./job folder present)."""
    more, after_flag = [], False
    for a in args:
        if not after_flag and "=" not in a and not a.startswith(("-", "~")) and Path(a).is_dir():
            more.append(a)
        after_flag = a in VALUE_FLAGS
    return more


def refuse_eval_env_group(command: str, args: list[str]) -> None:
    """`ddpg eval env=walker_walk`: the env group is train's; eval's env is the checkpoint's."""
    from ddpg_cli.errors import UserError

    group = next((a for a in args if a.startswith("env=")), None)
    if command == "eval" and group:
        raise UserError(
            f"ddpg eval takes its env from the checkpoint: {group} picks a group for ddpg "
            "train; override the stored env's keys instead (env.seed=5, env.id=...)"
        )


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] in ("-h", "--help", "help"):
        width = max(len(c) for c in COMMANDS)
        commands = "\n".join(f"  {c:<{width}}  {doc}" for c, (_, doc) in COMMANDS.items())
        print(USAGE.format(commands=commands))
        return
    if argv[0] in ("-sc", "--shell-completion"):
        _complete(argv[1:])
        return
    if argv[0].startswith("--shell-completion="):
        _complete([argv[0].split("=", 1)[1], *argv[1:]])
        return
    command, args = argv[0], argv[1:]
    if command not in COMMANDS:
        print(
            f"ddpg: error: unknown command '{command}'; choose one of: {', '.join(COMMANDS)}", file=sys.stderr
        )
        sys.exit(2)
    if command in POSITIONAL and args and "=" not in args[0] and not args[0].startswith("-"):
        args = [f"{POSITIONAL[command]}={args[0]}", *args[1:]]
    args = quote_lists(command, args)
    from ddpg_cli.errors import UserError, report

    try:
        if command in POSITIONAL:
            more = more_directories(args)
            if more:
                raise UserError(
                    f"ddpg {command} takes one directory ({POSITIONAL[command]}=...); also given: "
                    f"{', '.join(more)}. Gather the runs under one directory and pass that"
                )
        refuse_eval_env_group(command, args)
        if command == "train":
            from ddpg_cli.config import renamed_hint

            hint = renamed_hint(args)
            if hint:
                raise UserError(hint)
            args = resume_args(args)
        check_composes(command, args)
    except UserError as err:
        report(err)
        sys.exit(err.exit_code)
    run_command(command, with_sweeper_defaults(args))


if __name__ == "__main__":
    main()
