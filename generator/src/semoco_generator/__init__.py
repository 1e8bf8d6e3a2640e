"""semoco-generator: the dual-axis motion language model (text-to-motion, motion prediction).

Consumes packet shards written by ``semoco-tokenizer cache``. The models,
training and sampling land with the generator issues; this package already
installs and exposes its command so the pipeline's layout is fixed.
"""

__version__ = "0.1.0"
