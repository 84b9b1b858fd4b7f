"""A minimal closed loop (controller + plant + perception + contact) for the MPC tests, on the World."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ttd_gym.config import CrowdConfig, PerceptionConfig, RobotConfig, preset
from ttd_gym.crowd import Crowd
from ttd_gym.world import World, WorldConfig


@dataclass
class Run:
    states: list = field(default_factory=list)
    intervals: list = field(default_factory=list)
    steps: list = field(default_factory=list)
    contact: object = None


def closed_loop(controller, preset_name="fine", crowd=None, seconds=20.0, vref=(0.5, 0.0),
                robot=None, perception=None, seed=0, stop_at_contact=True):
    robot = robot or RobotConfig()
    disc = preset(preset_name)
    controller.configure(robot, disc)
    crowd = crowd if crowd is not None else Crowd.empty()
    perception = perception or PerceptionConfig()
    world = World(WorldConfig(robot=robot, discretisation=disc, crowd=CrowdConfig(size=len(crowd)),
                              perception=perception))
    world.reset(np.random.default_rng(seed), crowd)
    run = Run(states=[world.state])
    for _ in range(int(round(seconds / disc.period))):
        step = world.step(controller, np.asarray(vref, dtype=float))
        run.steps.append(step.control)
        run.intervals.append(step.interval)
        run.states.append(world.state)
        if step.contact is not None and run.contact is None:
            run.contact = step.contact
            if stop_at_contact:
                break
    return run
