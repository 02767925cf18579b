"""SelfOracle (Stocco et al. 2020): the autoencoder's reconstruction error of the frame (a VAE's
sampled latent drawn from the episode's generator)."""

from marmot_hub.monitors.base import Monitor


class SelfOracle(Monitor):
    def __init__(self, autoencoder, name: str):
        self.autoencoder, self.name = autoencoder, name
        self.start_episode()

    def score_batch(self, frames, outputs=None):
        return self.autoencoder.predict(frames, self.rng)
