"""Rigid-body dynamics: chains, Newton–Euler, the seed's closed form, and the model registry."""

from planner.dynamics import builtin, benchmarks  # noqa: F401 - registers the built-in families and benchmarks
from planner.dynamics.chain import Chain, Joint, Link
from planner.dynamics.models import (Family, ListParam, Model, Param, build_model, list_models, model_catalog,
                                     register, register_ode_model)
from planner.dynamics.seed_arm import seed_arm_hvg, seed_arm_torque
from planner.dynamics.urdf import SHIPPED, Robot, load_robot, robot_model, shipped_model

__all__ = ["Chain", "Joint", "Link", "Family", "ListParam", "Model", "Param", "build_model", "list_models",
           "model_catalog", "register", "register_ode_model", "seed_arm_hvg", "seed_arm_torque",
           "SHIPPED", "Robot", "load_robot", "robot_model", "shipped_model"]
