"""Configuration of NVIDIA's Dave-2 as ThirdEye trains it for the Udacity simulator (SPEC §11b)."""

from dataclasses import dataclass, field


@dataclass
class Dave2Config:
    architecture: str = "dave2"
    crop_top: int = 60  # sky removed (rows)
    crop_bottom: int = 25  # the car's bonnet removed (rows)
    input_shape: tuple[int, int] = (80, 160)  # (H, W) the crop is resized to
    activation: str = "elu"  # of every hidden layer (ThirdEye's MC-dropout model: relu)
    dropout: float = 0.05  # after the last convolution (the MC-dropout variant: after every hidden layer)
    mc_dropout: bool = False  # dropout after every hidden layer, sampled at inference by MC Dropout
    mc_passes: int = 16  # the stochastic passes MC Dropout samples (ThirdEye: 16)
    # DeepCrime's network mutations, by the Keras model's layer index (0 the normalising Lambda,
    # 1-5 the convolutions, 6 the dropout, 7 flatten, 8-10 the hidden dense layers)
    layer_activation: dict[str, str] = field(default_factory=dict)  # layer -> activation (ACH)
    layer_regularisation: dict[str, str] = field(default_factory=dict)  # layer -> l1, l2 or l1_l2 (RAW)
    layer_dropout: dict[str, float] = field(default_factory=dict)  # "6" -> the rate of the dropout after the convolutions (RCD)
    loss: str = "mse"  # or "mae" (LCH)
