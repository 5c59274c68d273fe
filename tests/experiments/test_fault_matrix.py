"""The fault matrix: every fault of :func:`quadctl.experiments.fault_matrix.fault_cases` × adsc, lee and pid on a
12 s mission segment, each outcome asserted, and ``docs/fault-matrix.md`` in step with what the code computes.

A cell that changes means the behaviour under that fault changed: update :data:`EXPECTED` and regenerate the docs
with ``python -m quadctl.experiments.fault_matrix --out docs/fault-matrix.md`` (and say why in the commit).
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest

from quadctl.experiments import fault_matrix
from quadctl.experiments.fault_matrix import MatrixEntry, classify
from quadctl.sim import ExitStatus

CONTROLLERS = ("adsc", "lee", "pid")
DOC = Path(__file__).resolve().parents[2] / "docs" / "fault-matrix.md"
R, D, O, C = "recovered", "degraded", "out of bounds", "crashed"

#: Outcome per fault for (adsc, lee, pid).
EXPECTED = {
    "none": (R, R, R),
    "rotor 1 loss 30 %": (R, D, D),
    "rotor 1 loss 100 %": (C, C, C),
    "rotor 1 stuck": (D, D, D),
    "rotor 1 stuck at 95 %": (D, C, D),  # airmode (before errata E29): (C, C, C)
    "speed limit 70.5 rad/s": (R, R, R),
    "speed limit 69.5 rad/s": (C, C, C),
    "sensor noise": (R, R, R),
    "sensor bias": (D, D, D),
    "dropout 0.5 s": (D, R, D),
    "position stuck": (O, O, O),
    "gyro stuck": (R, C, C),
    "delay 20 ms": (R, R, R),
    "rate 50 Hz": (R, R, R),
    "step wind 5 m/s": (D, D, D),
    "gust 12 m/s": (D, D, D),
    "impact": (R, R, R),
    "payload +0.3 kg": (R, D, D),
}


@pytest.fixture(scope="module")
def matrix() -> dict[tuple[str, str], MatrixEntry]:
    return {(e.fault, e.controller): e for e in fault_matrix.fault_matrix(CONTROLLERS)}


def test_every_fault_of_the_issue_is_a_row() -> None:
    names = [c.name for c in fault_matrix.fault_cases()]
    assert names == list(EXPECTED)
    for word in (
        "loss",
        "stuck",
        "speed limit",
        "noise",
        "bias",
        "dropout",
        "delay",
        "rate",
        "step wind",
        "gust",
        "impact",
        "payload",
    ):
        assert any(word in n for n in names), word


@pytest.mark.slow
@pytest.mark.parametrize("fault", list(EXPECTED))
def test_outcome(matrix: dict[tuple[str, str], MatrixEntry], fault: str) -> None:
    got = tuple(matrix[fault, c].outcome for c in CONTROLLERS)
    detail = {c: (matrix[fault, c].status, round(matrix[fault, c].final_err, 3)) for c in CONTROLLERS}
    assert got == EXPECTED[fault], f"{fault}: {detail}"
    for c in CONTROLLERS:
        e = matrix[fault, c]
        if e.outcome == C:
            # a controlled crash: a physical exit status after the fault, never a NaN (the input guard holds)
            assert e.status in ("CRASHED", "DIVERGED"), e
            assert fault_matrix.MATRIX_T_FAULT < e.t_event <= fault_matrix.MATRIX_DURATION, e
        else:
            assert e.status == "COMPLETED" and math.isnan(e.t_event), e
            assert math.isfinite(e.max_err) and e.final_err <= e.max_err + 1e-12


@pytest.mark.slow
def test_docs_table_is_up_to_date(matrix: dict[tuple[str, str], MatrixEntry]) -> None:
    """docs/fault-matrix.md shows the outcomes this code computes (regenerate it if this fails)."""
    text = DOC.read_text(encoding="utf-8")
    assert text == fault_matrix.matrix_markdown(list(matrix.values())), (
        "docs/fault-matrix.md is stale: python -m quadctl.experiments.fault_matrix --out docs/fault-matrix.md"
    )
    rows = {m.group(1): m.group(2) for m in re.finditer(r"^\| ([^|]+?) \| (.+) \|$", text, re.M)}
    for fault, outcomes in EXPECTED.items():
        cells = [c.strip() for c in rows[fault].split("|")]
        assert [re.sub(r"[*]", "", c).split(" (")[0] for c in cells] == list(outcomes)


@pytest.mark.parametrize(
    ("status", "final", "base", "outcome"),
    [
        (ExitStatus.COMPLETED, 0.02, 0.015, R),
        (ExitStatus.COMPLETED, 0.0649, 0.015, R),  # within base + 5 cm
        (ExitStatus.COMPLETED, 0.39, 0.2, R),  # within 2 × base
        (ExitStatus.COMPLETED, 0.066, 0.015, D),
        (ExitStatus.COMPLETED, 1.0, 0.015, D),
        (ExitStatus.COMPLETED, 1.01, 0.015, O),
        (ExitStatus.CRASHED, 0.0, 0.015, C),
        (ExitStatus.DIVERGED, 0.0, 0.015, C),
        (ExitStatus.NAN, 0.0, 0.015, C),
    ],
)
def test_classify(status: ExitStatus, final: float, base: float, outcome: str) -> None:
    assert classify(int(status), final, base) == outcome
