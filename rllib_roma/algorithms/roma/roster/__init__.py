"""RoMA's roster runtime: who takes part (`dynamic_agents`), how a newcomer starts
(`start_search`), how a change reaches the learners and env runners (`roster_sync`), and
the callback that drives it after every iteration (`dynamic_agents_callback`)."""
