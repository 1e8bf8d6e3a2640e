"""Training the codec: the window data module, the losses, the Lightning module, the Lightning-CLI
plumbing of ``semoco-tokenizer fit`` / ``validate`` and the tokenizer ablation."""
