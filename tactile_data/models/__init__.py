"""The bundled models (CONTRACT §5): the NDConv layer of Zhao et al. so far."""

from tactile_data.models.ndconv import NDConv3d, window_abs_sum

__all__ = ["NDConv3d", "window_abs_sum"]
