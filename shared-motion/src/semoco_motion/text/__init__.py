"""Text encoders (token features behind one interface) and the caption feature store."""

from semoco_motion.text.encoders import (
    MAX_TOKENS,
    HashTextEncoder,
    HFTextEncoder,
    TextEncoder,
    available_text_encoders,
    get_text_encoder,
    minilm_directory,
    register_text_encoder,
)
from semoco_motion.text.store import TextFeatureStore, TextStoreMismatchError, build_text_store, caption_key

__all__ = [
    "MAX_TOKENS",
    "HFTextEncoder",
    "HashTextEncoder",
    "TextEncoder",
    "TextFeatureStore",
    "TextStoreMismatchError",
    "available_text_encoders",
    "build_text_store",
    "caption_key",
    "get_text_encoder",
    "minilm_directory",
    "register_text_encoder",
]


def add_text_commands(subparsers) -> None:
    """Register the ``text`` subcommands on an argparse subparsers object (see :mod:`.cli`)."""
    from semoco_motion.text.cli import add_text_commands as _add

    _add(subparsers)
