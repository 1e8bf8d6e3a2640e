"""semoco-tokenizer: the SeMoCo semantic-first motion codec (training, export, packet cache, evaluation).

Where things are::

    models/          the codec: config, encoder/decoder, quantizers, semantic head, packet columns
    train/           training: window data module, losses, Lightning module, the Lightning-CLI
                     plumbing of `fit` / `validate`, the tokenizer ablation
    export.py        training checkpoint -> exported codec folder
    codec_folder.py  the exported codec folder's format and its checked reader
    inference.py     load an exported codec, encode records, decode packets (the public API)
    streaming.py     streaming decode: frames out as soon as they are final
    packets.py       the packet-shard format: names, writer, meta.json, the one reader
    cache.py         `cache`: every corpus clip encoded once into packet shards
    motion_files.py  `encode` / `decode`: one motion file <-> one packets file
    evaluate.py      `evaluate`: the reconstruction report of a codec on a corpus split
    plots.py         the report's and the training run's figures
    corpus_pass.py   what the commands reading a whole corpus split share
    cli.py           the `semoco-tokenizer` command line
"""

__version__ = "0.1.0"
