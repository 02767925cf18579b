"""The model zoo: LeoRover driving networks and SelfOracle autoencoders (SPEC §11-§12)."""

from marmot_hub.models.hub import ARCHITECTURES, MarmotModel, load_model
from marmot_hub.models.leorover.configuration_leorover import LeoRoverConfig
from marmot_hub.models.leorover.modeling_leorover import LeoRoverNet
from marmot_hub.models.selforacle.configuration_selforacle import SelfOracleConfig
from marmot_hub.models.selforacle.modeling_selforacle import SelfOracleAutoencoder

__all__ = ["ARCHITECTURES", "LeoRoverConfig", "LeoRoverNet", "MarmotModel", "SelfOracleAutoencoder",
           "SelfOracleConfig", "load_model"]
