"""The bundled models (CONTRACT §5): the NDConv layer and network of Zhao et al. and the kernel
logistic regression of Hyttinen et al. so far."""

from tactile_data.models.klr import KernelLogisticRegression, PrototypeKLR, gaussian_kernel
from tactile_data.models.ndconv import NDConv3d, window_abs_sum
from tactile_data.models.ndconv_net import PAPER_PARAMETERS, PRESETS, NDConvNet, Preset

__all__ = ["PAPER_PARAMETERS", "PRESETS", "KernelLogisticRegression", "NDConv3d", "NDConvNet", "Preset",
           "PrototypeKLR", "gaussian_kernel", "window_abs_sum"]
