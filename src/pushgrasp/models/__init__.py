"""The fully convolutional Q-network: trunks, CBAM attention, rotations, dueling heads."""

from pushgrasp.models.attention import CBAM, ChannelAttention, SpatialAttention
from pushgrasp.models.qnetwork import (
    QNetwork,
    QNetworkConfig,
    QOutput,
    check_device,
    native_bf16,
    resolve_precision,
    select_q,
)
from pushgrasp.models.rotation import (
    CanvasGeometry,
    action_direction,
    minimal_canvas,
    rotate_in,
    rotate_out,
    rotation_angle,
)
from pushgrasp.models.trunks import TRUNKS, Trunk, WeightLoadReport, load_imagenet_weights, make_trunk
from pushgrasp.numerics import PRECISIONS

__all__ = [
    "CBAM",
    "PRECISIONS",
    "TRUNKS",
    "CanvasGeometry",
    "ChannelAttention",
    "QNetwork",
    "QNetworkConfig",
    "QOutput",
    "SpatialAttention",
    "Trunk",
    "WeightLoadReport",
    "action_direction",
    "check_device",
    "load_imagenet_weights",
    "make_trunk",
    "minimal_canvas",
    "native_bf16",
    "resolve_precision",
    "rotate_in",
    "rotate_out",
    "rotation_angle",
    "select_q",
]
