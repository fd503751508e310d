"""CuGRO, the paper's continual offline RL: config, methods, the learner (Algorithm 1) and its phases,
critic, returns, policy, checkpoint + manifest, distributed training, datasets, loops."""
