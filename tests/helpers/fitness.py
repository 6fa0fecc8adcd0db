"""Synthetic fitnesses on one periodic gene for the 1-step GA's tests (amsipd.preview.ga.Fitness)."""

import numpy as np

from amsipd.core.angles import wrap
from amsipd.preview.ga import Evaluation


class Peak:
    """S = cos(g - centre); the centre moves with the target (target[0], rad)."""

    n_genes = 1
    periodic = np.ones(1, bool)

    def __init__(self, nan: bool = False):
        self.nan = nan

    def S(self, g: np.ndarray, target) -> np.ndarray:
        return np.cos(g - float(target[0]))

    def __call__(self, genes, target):
        S = self.S(genes[:, 0], target)
        if self.nan:
            S = np.full_like(S, np.nan)
        z = np.zeros_like(S)
        return Evaluation(S, S, z, z, genes.copy(), np.ones(len(S), bool), genes.copy())

    def random_genes(self, rng, count):
        return rng.uniform(-np.pi, np.pi, size=(count, 1))

    def genes_of(self, q):
        return np.asarray(q, float)[:1].copy()

    def repair(self, genes):
        return wrap(genes)


class TwoPeaks(Peak):
    """A peak of height 1 at 0 and one of height target[0] at pi, each a Gaussian bump of 0.3 rad."""

    def S(self, g: np.ndarray, target) -> np.ndarray:
        return np.exp(-(wrap(g) / 0.3) ** 2) + float(target[0]) * np.exp(-(wrap(g - np.pi) / 0.3) ** 2)
