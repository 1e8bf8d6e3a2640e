"""Inference: sampling packets from a DualAxisLM, prompts -> motion files, observed motion -> continuations."""
