"""SelfOracle (Stocco et al. 2020): the autoencoder's reconstruction error of the frame."""

from marmot_hub.monitors.base import Monitor


class SelfOracle(Monitor):
    def __init__(self, autoencoder, name: str):
        self.autoencoder, self.name = autoencoder, name

    def score_batch(self, frames, outputs=None):
        return self.autoencoder.predict(frames)
