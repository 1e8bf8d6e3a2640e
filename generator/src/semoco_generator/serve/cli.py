"""The ``semoco-generator serve`` command line (kept apart so that ``cli.py`` imports no viewer code)."""

from __future__ import annotations

import argparse

from semoco_generator.options import add_precision_option


def _serve(a: argparse.Namespace) -> int:
    from semoco_generator.options import ServeOptions
    from semoco_generator.serve.text_to_motion import GeneratorApp
    from semoco_motion.viewer.app import import_viser, serve_forever

    options = ServeOptions(a.model, a.codec, host=a.host, port=a.port, device=a.device, text_encoder=a.text_encoder,
                           predictor_dir=a.predictor, corpus_dir=a.corpus, corpus_split=a.split,
                           precision=a.precision)  # fmt: skip
    import_viser()  # the user error about the optional extra comes before the model loads
    app = GeneratorApp(options)
    print(f"semoco-generator serve: {app.url}  (model {app.meta['model_id']}; Ctrl-C stops)", flush=True)
    serve_forever(app.viewer)
    return 0


def add_serve_command(sub: argparse._SubParsersAction) -> None:
    s = sub.add_parser(
        "serve",
        help="a local web page: type a prompt and watch the motion appear in 3D as it is generated",
        description="Serves the 3D viewer (semoco-motion view) with a prompt box, length, CFG scale, seed and "
        "number of samples. Packets stream from the sampler through the streaming decoder to the page; finished "
        "samples download as .npz, .bvh and .gif. Needs the viewer extra: pip install './shared-motion[viewer]'.",
    )
    s.add_argument("--model", required=True, help="exported text-to-motion model (semoco-generator export)")
    s.add_argument("--codec", required=True, help="exported codec the model's packets came from")
    s.add_argument(
        "--predictor",
        default=None,
        help="exported motion predictor: adds 'Continue a motion' (a corpus clip or an uploaded BVH)",
    )
    s.add_argument("--corpus", default=None, help="corpus whose clips the predictor panel offers")
    s.add_argument("--split", default="test", help="split of --corpus to offer (default: test)")
    s.add_argument("--host", default="127.0.0.1", help="interface to listen on (default: loopback only)")
    s.add_argument("--port", type=int, default=8080)
    s.add_argument(
        "--text-encoder", default=None, help="encoder spec when its weights live in a local folder"
    )
    s.add_argument("--device", default="cpu")
    add_precision_option(s)
    s.set_defaults(func=_serve)
