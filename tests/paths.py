"""The path matrix: for each behaviour the tests guard, the settings that send it down a code
path of its own, and the test that follows each one. A behaviour tested on one path only lets
a mistake on another pass (a resume checked on the paper preset, which draws nothing from
torch's random stream that TD3's target smoothing draws from on every update; an evaluation
checked with its video off); so each row here is a path a user takes, and a test runs it.

`cases(behaviour)` gives a behaviour's rows as pytest parameters (its `overrides`, with the
row's id; `thorough` rows marked so, out of `make test-fast`); the test named by `TESTS` is
parametrized over them (tests/test_paths.py checks that it is, and that every row is run by
some test or says why not). Rows whose path another test follows name that test in `by`.

`python -m tests.paths` prints the matrix as a table (docs/tests.md has it).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import pytest


@dataclass(frozen=True)
class Row:
    axis: str  # preset, variant, replay, run kind, video, checkpoint.buffer, ...
    setting: str
    overrides: tuple[str, ...] = ()
    thorough: bool = False
    by: str | None = None  # another test follows this path: "tests/test_x.py::test_name"
    why: str = ""  # what of the path that test leaves untested, and why
    marks: tuple = field(default=(), compare=False)

    @property
    def id(self) -> str:
        return f"{self.axis}={self.setting}".replace(" ", "_")


# the pixel runs' smallest sensible settings (dm_control renders each agent step)
PIXELS = (
    "env=cartpole_balance",
    "variant=pixels",
    "network.filters=8",
    "network.hidden_sizes=[32,32]",
    "buffer.capacity=2000",
)

LOOP = "what the loop stores"
RESUME = "what a resume restores and draws"
REPLAY = "what the replay samples and weights"
EVAL = "what an evaluation runs and logs"
SWEEP_JOB = "what a sweep job does with what it finds"
PROVENANCE = "what provenance records"
STATS = "the statistics and verdicts"

MATRIX: dict[str, list[Row]] = {
    LOOP: [
        Row("replay", "uniform", ("buffer.n_step=1",)),
        Row("replay", "n-step", ("buffer.n_step=3",)),
        Row("replay", "prioritized", ("buffer=prioritized", "buffer.n_step=3")),
        Row("preset", "tuned", ("preset=tuned",)),  # action repeat 2, n-step 3, Gaussian noise
        Row("preset", "td3", ("preset=td3",)),
        Row(
            "variant",
            "pixels",
            thorough=True,
            by="tests/test_loop.py::test_a_pixel_run_stopped_mid_episode_stores_what_the_env_gave_when_resumed",
        ),
        Row(
            "run kind",
            "population",
            by="tests/test_loop.py::test_a_populations_members_store_what_their_envs_gave_across_a_stop_mid_episode",
        ),
    ],
    RESUME: [
        Row("preset", "paper"),
        Row("preset", "tuned", ("preset=tuned",)),
        Row("preset", "td3", ("preset=td3",)),
        Row("preset", "td3_obs_norm", ("preset=td3_obs_norm",)),
        Row("replay", "prioritized", ("buffer=prioritized",)),
        Row("replay", "n-step", ("buffer.n_step=3",)),
        # no target nets (dpg_bn's row) and no batch norm (td3's, tuned's) each run fast
        Row("variant", "dpg", ("variant=dpg",), thorough=True),
        Row("variant", "dpg_bn", ("variant=dpg_bn",)),
        Row(
            "variant",
            "pixels",
            by="tests/test_run_state.py::test_a_pixel_replay_saved_mid_episode_keeps_episodes_apart_when_resumed",
            why="the frame replay's state across a resume only: a pixel episode is 1000 frames, so a"
            " resume from an episode's end that must equal the uninterrupted run renders 3 x 1500"
            " frames or more (50 s a row on 2 cores); not run",
        ),
        Row(
            "checkpoint.buffer",
            "false",
            by="tests/test_run_state.py::test_a_resume_that_restores_less_replay_than_the_run_had_is_written_into_its_provenance",
        ),
        Row(
            "run kind",
            "population",
            thorough=True,
            by="tests/test_population.py::test_stopping_and_resuming_a_population_restores_every_member",
        ),
        Row(
            "run kind",
            "sweep job",
            by="tests/test_requeue.py::test_a_warned_sweep_job_hands_on_the_signal_then_its_requeue_continues_the_run",
        ),
    ],
    REPLAY: [
        Row("replay", "uniform", ("uniform", "1", "flat")),
        Row("replay", "n-step", ("uniform", "3", "flat")),
        Row("replay", "prioritized", ("prioritized", "1", "flat")),
        Row("replay", "prioritized n-step", ("prioritized", "3", "flat")),
        Row("replay", "frames", ("uniform", "1", "frames")),
        Row("replay", "prioritized frames", ("prioritized", "1", "frames")),
    ],
    EVAL: [
        Row("video", "off", ("eval.video=false",)),
        Row("video", "on", ("eval.video=true", "eval.video_size=32", "eval.every=300")),
        Row("eval.q_stride", "0", ("eval.q_stride=0",)),
        Row("preset", "td3", ("preset=td3",)),
        Row(
            "variant",
            "pixels",
            (*PIXELS, "eval.video=true", "eval.video_size=32", "eval.episodes=2", "eval.every=150"),
            thorough=True,
        ),
    ],
    SWEEP_JOB: [
        Row("finds", "nothing", ("", "no")),
        Row("finds", "done", ("done", "yes")),
        Row("finds", "done without checkpoints", ("done", "no")),
        Row("finds", "interrupted with checkpoints", ("interrupted", "yes")),
        Row("finds", "interrupted before its first checkpoint", ("interrupted", "no")),
        Row("finds", "a member without its checkpoint", ("interrupted", "one")),
        Row("finds", "failed", ("failed", "yes")),
        Row("finds", "running on a gone process", ("running-gone", "yes")),
        Row("finds", "running on another host", ("running-elsewhere", "yes")),
        Row("finds", "an unreadable status", ("garbled", "yes")),
    ],
    PROVENANCE: [
        Row("source", "clean git tree", ("clean",)),
        Row("source", "tracked file changed", ("dirty",)),
        Row("source", "untracked file only", ("untracked",)),
        Row("source", "not a git checkout", ("none",)),
    ],
    STATS: [
        Row(
            "definition",
            "normalisation",
            by="tests/test_properties.py::test_normalised_scores_are_the_formula",
        ),
        Row("definition", "IQM", by="tests/test_properties.py::test_iqm_is_the_mean_of_the_middle_half"),
        Row(
            "definition",
            "P(A > B)",
            by="tests/test_properties.py::test_probability_of_improvement_is_the_mean_over_tasks_of_pairwise_wins",
        ),
        Row(
            "definition",
            "exact intervals",
            by="tests/test_properties.py::test_the_exact_intervals_are_the_quantiles_over_every_resample",
        ),
        Row(
            "definition",
            "leave-one-task-out",
            by="tests/test_properties.py::test_leave_one_task_out_is_the_range_over_the_tables_without_each_task",
        ),
    ],
}

TESTS: dict[str, str] = {
    LOOP: "tests/test_loop.py::test_what_the_loop_stores_is_what_the_env_gave_across_a_stop_mid_episode",
    RESUME: (
        "tests/test_run_state.py::test_a_run_killed_after_its_last_checkpoint_and_resumed_is_the_uninterrupted_run"
    ),
    REPLAY: "tests/test_properties.py::test_the_replay_holds_and_samples_what_a_plain_model_of_it_holds",
    EVAL: "tests/test_loop.py::test_evaluation_is_the_deterministic_policy_on_an_env_seeded_apart",
    SWEEP_JOB: "tests/test_requeue.py::test_what_a_sweep_job_finds_in_its_directory",
    PROVENANCE: "tests/test_run_state.py::test_provenance_records_the_source_as_git_sees_it",
    STATS: "",  # each definition its own property test (`by`)
}
"""The test parametrized over each behaviour's rows (those without `by`)."""


def rows(behaviour: str) -> list[Row]:
    """The rows that the behaviour's own test runs."""
    return [r for r in MATRIX[behaviour] if r.by is None]


def cases(behaviour: str) -> list:
    """pytest parameters of the behaviour's own rows: (overrides,) with the row's id."""
    return [
        pytest.param(r.overrides, id=r.id, marks=[pytest.mark.thorough] if r.thorough else [])
        for r in rows(behaviour)
    ]


def markdown() -> str:
    lines = ["| behaviour | axis | setting | tier | test |", "|---|---|---|---|---|"]
    for behaviour, its_rows in MATRIX.items():
        for r in its_rows:
            test = r.by or TESTS[behaviour]
            tier = "thorough" if r.thorough else "fast"
            note = f" ({r.why})" if r.why else ""
            lines.append(
                f"| {behaviour} | {r.axis} | {r.setting} | {tier} | `{test.split('::')[-1]}`{note} |"
            )
    return "\n".join(lines)


if __name__ == "__main__":
    print(markdown())


def over(base: list[str], overrides: tuple[str, ...] | list[str]) -> list[str]:
    """`base` with a row's overrides on top: a key or group the row sets replaces the base's."""
    keys = {o.split("=", 1)[0].lstrip("+~") for o in overrides}
    return [o for o in base if o.split("=", 1)[0].lstrip("+~") not in keys] + list(overrides)
