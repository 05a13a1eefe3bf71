"""Students: DRL learners (SAC, PPO), the synthetic competence student, and training loops.

Modules: ``sac`` and ``ppo`` (the torch students, paper defaults), ``nets`` (shared torch helpers
and the seeding convention), ``train`` (the loop: teacher tasks, forgetting, checkpoints),
``evaluate`` (test-set evaluation), ``records`` (the JSON-lines log, curriculum samples), ``cli``
(``tma student train``), ``testing`` (a tiny task-settable env), ``synthetic`` and
``synthetic_worker`` (the grid-competence student), ``synthetic_stump_tracks`` (its Stump Tracks
instance). Importing this package, ``synthetic`` or ``cli`` does not import torch.
"""
