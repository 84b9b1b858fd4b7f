"""A minimal closed loop (controller + plant + perception + contact) for the MPC tests."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ttd_gym.config import PerceptionConfig, RobotConfig, preset
from ttd_gym.crowd import Crowd
from ttd_gym.geometry import first_contact
from ttd_gym.perception import perceive
from ttd_gym.robot.plant import Plant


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
    plant = Plant(robot, disc)
    crowd = crowd if crowd is not None else Crowd.empty()
    perception = perception or PerceptionConfig()
    rng = np.random.default_rng(seed)
    state = plant.initial_state()
    run = Run(states=[state])
    for _ in range(int(round(seconds / disc.period))):
        zones = perceive(crowd, state.time, state.com[0], perception, rng)
        cs = controller.step(state, zones, np.asarray(vref, dtype=float))
        state, interval = plant.step(state, cs.cop_velocity, cs.landing, cs.advance)
        run.steps.append(cs)
        run.intervals.append(interval)
        run.states.append(state)
        if len(crowd):
            contact = first_contact(interval, crowd, robot.radius)
            if contact is not None and run.contact is None:
                run.contact = contact
                if stop_at_contact:
                    break
    return run
