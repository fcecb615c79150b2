"""The simulate stage: experiments in PyBullet with tendon actuation."""
