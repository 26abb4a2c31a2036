"""The robot's world (issue 13): sampled control, servos, motor limits, sensors, wrong models.

``simulate_regulation(world="robot")`` and ``simulate_turn(world="robot")`` run the paper's
scenarios as a robot would see them; ``world="ideal"`` runs today's loops unchanged. The
loop is a chain of blocks (:mod:`slipwmr.world.blocks`), each built from emitted functions
(:mod:`slipwmr.world.scenarios`); settings are the TOML sections ``[control]``,
``[actuators]``, ``[sensors]``, ``[controller_model]`` (:mod:`slipwmr.world.params`).
"""

from __future__ import annotations

from slipwmr.world.blocks import Block, WorldLoop, assemble
from slipwmr.world.params import Actuators, Control, ControllerModel, Sensors, World
from slipwmr.world.run import (
    RobotRegulation,
    RobotTurning,
    regulation_loop,
    simulate_regulation,
    simulate_turn,
)

__all__ = [
    "Actuators",
    "Block",
    "Control",
    "ControllerModel",
    "RobotRegulation",
    "RobotTurning",
    "Sensors",
    "World",
    "WorldLoop",
    "assemble",
    "regulation_loop",
    "simulate_regulation",
    "simulate_turn",
]
