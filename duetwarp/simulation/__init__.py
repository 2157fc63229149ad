"""The simulator: Newton/MuJoCo-Warp physics, the DuetEnv environment and its configuration."""
