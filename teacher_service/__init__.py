"""Teacher algorithms (pure), task spaces, expert knowledge, curricula and the teacher daemon."""
