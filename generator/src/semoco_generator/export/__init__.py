"""Exported generator directories (``model.safetensors`` + ``config.json``).

* :mod:`~semoco_generator.export.format`: the file format, read and checked without a model;
* :mod:`~semoco_generator.export.write`: ``semoco-generator export`` (checkpoint -> export);
* :mod:`~semoco_generator.export.load`: :func:`~semoco_generator.export.load.load_generator`, the
  model and its start anchor for inference.

Nothing is imported here: the model reads exports through ``format``, and importing the
model from this package's ``__init__`` would make that an import circle.
"""
