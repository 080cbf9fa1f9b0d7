"""A chain refuses data it cannot mean, with a message that says what is wrong.

(The dynamics themselves are checked against pin in ``tests/planner/dynamics/test_3d.py`` and against
closed forms in ``tests/planner/dynamics/test_dynamics.py``.)
"""

import pytest

from planner.dynamics import Chain, Joint, Link


def test_a_chain_with_more_joints_than_links_is_refused_saying_so():
    """Rules out a chain whose extra joint would silently carry no link (or index past the links)."""
    with pytest.raises(ValueError, match="^a chain needs one link per joint$"):
        Chain(joints=(Joint(), Joint()), links=(Link(1.0),))


def test_an_unknown_joint_type_is_refused_naming_it():
    """Rules out a "spherical" joint being treated as one of the two kinds it is not."""
    with pytest.raises(ValueError, match="^unknown joint type 'spherical'$"):
        Chain(joints=(Joint(), Joint(type="spherical")), links=(Link(1.0), Link(1.0)))


def test_a_valid_chain_counts_its_joints():
    assert Chain(joints=(Joint(), Joint(type="prismatic")), links=(Link(1.0), Link(2.0))).n == 2
