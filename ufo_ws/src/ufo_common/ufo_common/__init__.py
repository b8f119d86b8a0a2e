"""What every ufo package shares: arrays, YAML, rotations, time stamps, the module hardware
schema and the topic contract."""
