"""semoco-tokenizer: the SeMoCo semantic-first motion codec (training, export, packet cache, evaluation)."""

__version__ = "0.1.0"
