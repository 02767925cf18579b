"""Sharing: publish runs to a hub (local folder or Hugging Face), pull repositories back."""

from marmot_hub.hub.local import LocalHub
from marmot_hub.hub.publish import publish_run, pull

__all__ = ["LocalHub", "publish_run", "pull"]
