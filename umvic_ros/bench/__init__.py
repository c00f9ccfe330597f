"""Benchmarks that print figures (speed targets live here, not in timed tests).

``umvic_bench step``: per-controller step time on replayed closed-loop states (``step.py``);
``loop``: the 2 kHz two-process loop end to end (``loop.py``); ``lockstep``: lockstep steps
per second through DDS and in process (``lockstep.py``); ``sim``: the ROS-free simulator
(``umvic_ros.sim.bench``). The subcommands are listed in ``cli.SUBCOMMANDS``. ``soak.py``:
the soak run (``python -m umvic_ros.bench.soak``, not a subcommand).
"""
