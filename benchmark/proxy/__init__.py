"""The proxy benchmark: the paper's Stump Tracks challenges with synthetic students instead of DRL.

For each challenge (mostly unfeasible, mostly trivial, forgetting student, rugged difficulty,
diverse students), expert-knowledge level and registered teacher, synthetic students are trained
for a few thousand episodes with several seeds, through one teacher daemon over zenoh or
in-process; the results come out as the paper's Tables 4-6 (with Welch's t-tests against Random)
and a bar chart.

* :mod:`.students`: the challenge variants of the synthetic student (and the demo's student);
* :mod:`.plan`: the runs, from the teacher registry;
* :mod:`.execute`: running them (daemon or in-process, a pool of spawned worker processes);
* :mod:`.stats`, :mod:`.plot`: tables, t-tests, the PNG;
* :mod:`.cli`: ``python -m benchmark.proxy`` / ``tma bench proxy``.
"""
