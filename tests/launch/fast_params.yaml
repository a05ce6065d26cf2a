# Test speed-up for the launch tests (params_file:=tests/launch/fast_params.yaml): T(s'|s,a) from 4
# simulated samples per (cell, action) instead of 32, so the demonstrator, the learner and the executor are
# ready in a few seconds. Everything else is the packaged config/<node>.yaml.
demonstrator:
  ros__parameters:
    samples_per_pair: 4
learner:
  ros__parameters:
    samples_per_pair: 4
executor:
  ros__parameters:
    samples_per_pair: 4
