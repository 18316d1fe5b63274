"""The path matrix (tests/paths.py) is what the tests run: each behaviour's test is parametrized
over exactly its rows, and each row another test follows names a test that exists."""

from __future__ import annotations

import importlib

import pytest

from tests import paths


def function(node: str):
    """The test function of a "tests/test_x.py::test_name" node."""
    file, name = node.split("::")
    module = importlib.import_module(file.removesuffix(".py").replace("/", "."))
    fn = getattr(module, name, None)
    assert callable(fn), f"{node}: no such test"
    return fn


def parametrized_ids(fn) -> list[str]:
    marks = [m for m in getattr(fn, "pytestmark", []) if m.name == "parametrize"]
    ids = []
    for mark in marks:
        for value in mark.args[1]:
            if hasattr(value, "id") and value.id:
                ids.append(value.id)
    return ids


@pytest.mark.parametrize("behaviour", [b for b in paths.MATRIX if paths.TESTS[b]])
def test_each_behaviours_test_runs_every_row_of_its_own(behaviour):
    fn = function(paths.TESTS[behaviour])
    own = [r.id for r in paths.rows(behaviour)]
    assert own, f"{behaviour}: no row of its own"
    assert parametrized_ids(fn) == own, f"{paths.TESTS[behaviour]} is not parametrized over paths.cases"


@pytest.mark.parametrize("behaviour", list(paths.MATRIX))
def test_every_row_another_test_follows_names_a_test_that_exists(behaviour):
    for row in paths.MATRIX[behaviour]:
        if row.by:
            function(row.by)
    ids = [r.id for r in paths.MATRIX[behaviour]]
    assert len(ids) == len(set(ids)), f"{behaviour}: a row twice"


def test_the_matrix_covers_each_axis_the_issue_names():
    """The settings that change a code path: the presets, the variants, each replay, the run
    kinds, the video, checkpoint.buffer; each is a row of some behaviour."""
    seen = {(r.axis, r.setting) for rows in paths.MATRIX.values() for r in rows}
    for preset in ("paper", "tuned", "td3", "td3_obs_norm"):
        assert ("preset", preset) in seen, preset
    for variant in ("dpg", "dpg_bn", "pixels"):
        assert ("variant", variant) in seen, variant
    for replay in ("uniform", "prioritized", "n-step", "frames"):
        assert ("replay", replay) in seen, replay
    for kind in ("population", "sweep job"):
        assert ("run kind", kind) in seen, kind
    assert {("video", "on"), ("video", "off"), ("checkpoint.buffer", "false")} <= seen
