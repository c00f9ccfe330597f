"""MuJoCo simulation of the series-elastic arm and its interaction worlds (no rclpy).

    from umvic_ros.sim import SeaArmSim
    sim = SeaArmSim(world="bar", seed=0)

Modules: ``builder`` (MjSpec model: URDF + rotors + spring tendons + motors), ``worlds``
(config/worlds/*.yaml, placement rules, objects), ``sensors`` (noise, wrench estimate),
``perturbation`` (plant-only mismatch), ``arm`` (SeaArmSim), ``faults`` (fault injection on
states and commands), ``lockstep`` (one control period: sense, faults, events, truth, step),
``truth`` (the evaluation vector's layout), ``telemetry`` (per-step records of the realtime
loop), ``export`` (``main(argv)`` behind ``sea_arm_sim --export-mjcf PATH [--world NAME]``),
``probe`` (the fixed-gain probe used by the button-force rule), ``bench`` (steps per second).
"""

from umvic_ros.sim.arm import SeaArmSim
from umvic_ros.sim.sensors import Sensors
from umvic_ros.sim.worlds import WORLD_NAMES, World, WorldError, load_world

__all__ = ["SeaArmSim", "Sensors", "World", "WorldError", "WORLD_NAMES", "load_world"]
