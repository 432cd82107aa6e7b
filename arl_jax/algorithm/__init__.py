"""Algorithm 1 as one pure step of one seed (``step``), scanned and vmapped by the chunk runner
(``chunk``) over the program's seeds (``trainer``); each method's curriculum rule (``curriculum``),
the replay buffers and relabeling (``buffer``), evaluation and its rollouts (``evaluation``,
``rollout``), and seeds spread over devices (``sharding``). Imports the learners, never the run
around it."""
