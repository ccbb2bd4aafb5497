"""RoMA's joint-data path: sampling one cycle (`cycle_sampler`), episodes to time-aligned
joint rows (`joint_episodes`), and the joint replay a centralized critic samples
(`joint_replay_buffer`)."""
