"""The paper's reproduction (docs/reproduction.md): pretraining, the experiments, their report."""
