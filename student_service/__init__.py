"""Students: DRL learners (SAC, PPO), the synthetic competence student, and training loops."""
