"""The learners, each a pure update over its own state: SAC (the forward and the reset policy), RND
(the reset policy's novelty reward), the success discriminator C, and the networks they share.
They import nothing of the algorithm or of the run around it."""
