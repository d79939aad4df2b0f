"""The deployable controller: the bundle (ONNX policy + shield + model card), the registry gate,
the drift statistics. A site controller needs only `load_controller` (numpy + onnxruntime)."""

from pipeline.deploy.runtime import BundleError, load_controller

__all__ = ["BundleError", "load_controller"]
