"""The bundled models (CONTRACT §5): the NDConv layer of Zhao et al. and the kernel logistic
regression of Hyttinen et al. so far."""

from tactile_data.models.klr import KernelLogisticRegression, gaussian_kernel
from tactile_data.models.ndconv import NDConv3d, window_abs_sum

__all__ = ["KernelLogisticRegression", "NDConv3d", "gaussian_kernel", "window_abs_sum"]
