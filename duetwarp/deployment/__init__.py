"""Leaving the simulator: export (TorchScript/ONNX), shipping a trained policy, sim-to-sim replay in native MuJoCo."""
