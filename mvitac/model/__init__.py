"""The model: backbones and their initialisation, the MViTac network with its momentum copies,
the InfoNCE objective, the momentum update and the image transforms the encoders see."""

from .network import OBJECTIVES, Embeddings, MViTac, build_mvitac

__all__ = ["MViTac", "build_mvitac", "Embeddings", "OBJECTIVES"]
