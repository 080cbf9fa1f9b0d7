"""The task-space code's digest and the pose cost terms' coefficients, run at first use.

- The digest that the task-space rows' structure keys carry (so that the NLP's disk cache misses
  when that code changes) is SHA-256 of the package's modules and the kinematics and geometry
  they are built from, read on first use: importing the package reads no file.
- The pose cost terms' features and coefficients, dotted, are ``w_p |p - p_t|^2 + w_R |R - R_t|_F^2``
  of a turntable's arm, whose pose is known in closed form (``p = 0.5 (cos q, sin q, 0)``,
  ``R = Rz(q)``).
"""

from __future__ import annotations

import hashlib
import math
import pkgutil
import subprocess
import sys
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

import planner.dynamics.geometry
import planner.dynamics.kinematics
import planner.terms.task_space
from planner.dynamics import robot_model
from planner.errors import ModelError
from planner.terms.costs import cost_terms
from planner.terms.task_space import PoseCost, spec
from planner.terms.task_space.pose_costs import _pose_features
from tests.planner.terms.test_task_space_truth import TURNTABLE
from tests.support import REPO


def test_the_digest_covers_every_task_space_module_and_the_kinematics_and_geometry():
    """The files are the package's modules (as pkgutil lists them, and ``__init__``) in name order,
    then kinematics and geometry; the digest is SHA-256 of their bytes in that order."""
    pkg = Path(planner.terms.task_space.__file__).resolve().parent
    files = sorted([pkg / "__init__.py", *(pkg / f"{m.name}.py" for m in pkgutil.iter_modules([str(pkg)]))])
    files += [Path(planner.dynamics.kinematics.__file__).resolve(), Path(planner.dynamics.geometry.__file__).resolve()]
    assert [f.resolve() for f in spec._code_files()] == files
    want = hashlib.sha256(b"".join(f.read_bytes() for f in files)).hexdigest()[:16]
    assert spec.code_digest() == want


def test_the_digest_changes_with_any_byte_of_any_file_and_with_their_order(tmp_path):
    files = []
    for i, text in enumerate([b"alpha", b"beta", b"gamma"]):
        files.append(tmp_path / f"m{i}.py")
        files[-1].write_bytes(text)
    base = spec._code_digest(files)
    assert len(base) == 16 and int(base, 16) >= 0
    assert base == hashlib.sha256(b"alphabetagamma").hexdigest()[:16]
    assert spec._code_digest(files[::-1]) != base
    for f in files:
        old = f.read_bytes()
        f.write_bytes(old[:-1] + bytes([old[-1] ^ 1]))
        assert spec._code_digest(files) != base, f.name
        f.write_bytes(old)
    assert spec._code_digest(files) == base


def test_importing_the_task_space_package_reads_no_code_for_its_digest():
    """A fresh interpreter: after ``import planner`` and the task-space package (which registers
    the pose cost terms), the digest has not been computed; a structure key computes it."""
    code = ("import planner, planner.terms.task_space as ts\n"
            "from planner.terms.task_space import spec\n"
            "print(spec.code_digest.cache_info().currsize)\n"
            "spec.code_digest()\n"
            "print(spec.code_digest.cache_info().currsize)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, check=True)
    assert out.stdout.split() == ["0", "1"], out.stderr


@pytest.fixture(scope="module")
def turntable():
    model, _ = robot_model(TURNTABLE, "turntable")
    return model


def _closed_form(q: float, entry: PoseCost) -> float:
    """``w_p |p - p_t|^2 + w_R |R - R_t|_F^2`` of the arm at ``q`` (terms without a target are 0)."""
    p = 0.5 * np.array([math.cos(q), math.sin(q), 0.0])
    R = np.array([[math.cos(q), -math.sin(q), 0.0], [math.sin(q), math.cos(q), 0.0], [0.0, 0.0, 1.0]])
    out = 0.0
    if entry.position is not None:
        out += entry.weight_position * float(np.sum((p - np.asarray(entry.position)) ** 2))
    if entry.orientation() is not None:
        out += entry.weight_orientation * float(np.sum((R - entry.orientation()) ** 2))
    return out


@pytest.mark.parametrize("name", ["final_pose", "pose"])
@pytest.mark.parametrize("target", [dict(position=[0.1, -0.3, 0.2], rpy=[0.3, -0.2, 1.1]),
                                    dict(position=[0.4, 0.1, -0.05]), dict(rpy=[0.0, 0.5, -2.0])],
                         ids=["both", "position", "orientation"])
def test_a_pose_terms_coefficients_dotted_with_its_features_are_the_weighted_pose_error(turntable, name, target):
    """Weights 2.5 and 0.7, three arm angles: the term's coefficients times its features at q are
    the closed form; a target without a position or an orientation contributes nothing of it."""
    term = {t.name: t for t in cost_terms()}[name]
    entry = PoseCost(frame="arm", weight_position=2.5, weight_orientation=0.7, **target)
    c = term.coefficient_values(entry, turntable)
    assert c.shape == (14,)
    for q in (0.0, 0.9, -2.4):
        phi = np.asarray(ca.DM(_pose_features(turntable, ca.DM([q]), "arm"))).ravel()
        assert float(c @ phi) == pytest.approx(_closed_form(q, entry), rel=1e-12, abs=1e-12)


@pytest.mark.parametrize("name", ["final_pose", "pose"])
def test_a_pose_terms_structure_is_its_frame_and_the_digest_and_an_unknown_frame_is_named(turntable, name):
    term = {t.name: t for t in cost_terms()}[name]
    assert term.structure(PoseCost(frame="arm", position=[0.0, 0.0, 0.0]), turntable) == ("arm", spec.code_digest())
    for part in (term.structure, term.coefficient_values):
        with pytest.raises(ModelError, match=rf"cost\.{name}\.frame"):
            part(PoseCost(frame="nowhere", position=[0.0, 0.0, 0.0]), turntable)
