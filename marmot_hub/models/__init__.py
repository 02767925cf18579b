"""The model zoo: driving networks and SelfOracle autoencoders (SPEC §11-§12), one folder per
family (configuration + modeling), classes found from their config's `architecture`."""

from marmot_hub.models.dave2.configuration_dave2 import Dave2Config
from marmot_hub.models.dave2.modeling_dave2 import Dave2Net
from marmot_hub.models.hub import ARCHITECTURES, MarmotModel, build_model, load_model, model_class, shared_model
from marmot_hub.models.index import ModelIndex
from marmot_hub.models.leorover.configuration_leorover import LeoRoverConfig
from marmot_hub.models.leorover.modeling_leorover import LeoRoverNet
from marmot_hub.models.selforacle.configuration_selforacle import SelfOracleConfig
from marmot_hub.models.selforacle.modeling_selforacle import AUTOENCODERS, SelfOracleAutoencoder

__all__ = ["ARCHITECTURES", "AUTOENCODERS", "Dave2Config", "Dave2Net", "LeoRoverConfig", "LeoRoverNet", "MarmotModel", "ModelIndex",
           "SelfOracleAutoencoder", "SelfOracleConfig", "build_model", "load_model", "model_class", "shared_model"]
