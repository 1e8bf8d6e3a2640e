"""semoco-generator: the dual-axis motion language model (text-to-motion, motion prediction).

Consumes packet shards written by ``semoco-tokenizer cache``. One folder per stage, the task
(text-to-motion or prediction) a file inside each:

* ``models/``: the dual-axis model (config, blocks, temporal axis, code predictor);
* ``train/``: data modules, objective, Lightning module, the ``fit`` / ``validate`` plumbing;
* ``infer/``: sampling packets, prompts -> motion files, observed motion -> continuations;
* ``eval/``: the evaluation reports of both tasks;
* ``serve/``: the local web page (``semoco-generator serve``);
* ``export/``: the exported model format, writing it and loading it;
* ``prediction_protocol.py``: how a prefix is observed, encoded and continued (shared by all stages);
* ``options.py``: what each command takes, checked; ``cli.py``: the command line.
"""

__version__ = "0.1.0"
