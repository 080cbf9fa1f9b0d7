"""Bad ``[feedback]`` input is refused naming the field and the reason."""

import pytest

from planner.errors import CollocateError
from planner.problem import bind
from tests.planner.feedback.support import acrobot_problem


@pytest.mark.parametrize("feedback,field,reason", [
    ({"Q": [1.0, 2.0, 3.0]}, "feedback.Q", "4 values"),
    ({"Qf": [1.0] * 5}, "feedback.Qf", "4 values"),
    ({"R": [0.1, 0.1]}, "feedback.R", "1 value"),
    ({"perturbation": [0.05, 0.05]}, "feedback.perturbation", "4 values"),
    ({"Q": -1.0}, "feedback.Q", "greater than or equal to 0"),
    ({"Q": [10.0, -10.0, 1.0, 1.0]}, "feedback.Q", "greater than or equal to 0"),
    ({"R": 0.0}, "feedback.R", "greater than 0"),
    ({"R": -0.1}, "feedback.R", "greater than 0"),
    ({"perturbation": -0.05}, "feedback.perturbation", "greater than or equal to 0"),
    ({"tol": 0.0}, "feedback.tol", "greater than 0"),
    ({"mismatch": {"m3": 1.05}}, "feedback.mismatch.m3", "no parameter 'm3'"),
    ({"mismatch": {"m2": -1.0}}, "feedback.mismatch.m2", "greater than 0"),
    ({"mismatch_link_mass": {"wrist": 1.05}}, "feedback.mismatch_link_mass.wrist", "no link or joint 'wrist'"),
    ({"starts": "all"}, "feedback.starts", "each"),
    ({"gain": 1.0}, "feedback.gain", "unknown field"),
])
def test_bad_feedback_is_refused_naming_the_field(feedback, field, reason):
    problem = acrobot_problem()
    problem["feedback"] = feedback
    with pytest.raises(CollocateError) as info:
        bind(problem)
    assert info.value.field is not None and info.value.field.startswith(field), info.value
    assert reason in str(info.value), info.value


def test_an_unknown_mismatch_parameter_lists_the_models_own():
    problem = acrobot_problem(mismatch={"mass2": 1.05})
    with pytest.raises(CollocateError) as info:
        bind(problem)
    assert info.value.field == "feedback.mismatch.mass2"
    assert "m2" in info.value.reason and "I2_33" in info.value.reason


def test_a_model_without_links_refuses_a_link_mass_mismatch():
    problem = {"model": {"name": "vanderpol"}, "initial": {"q": [0.0, 1.0]}, "final": {"q": [0.0, 0.0]},
               "horizon": {"T": 5.0}, "cost": {"effort": 1.0}, "feedback": {"mismatch_link_mass": {"x": 1.05}}}
    with pytest.raises(CollocateError) as info:
        bind(problem)
    assert info.value.field == "feedback.mismatch_link_mass.x"
