"""Algorithm 1 as one pure, vmapped step: the TrainState and the step (``trainer``), each method's
curriculum rule (``curriculum``), the replay buffers and relabeling (``buffer``), evaluation
rollouts (``rollout``), and seeds spread over devices (``sharding``). Imports the learners, never
the run around it."""
