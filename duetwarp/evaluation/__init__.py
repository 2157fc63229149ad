"""The paper's evaluation: the sampled-target protocol, model-based baselines, IK, the scenarios and report tables."""
