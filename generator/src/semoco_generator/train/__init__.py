"""Training the dual-axis models: data modules (text-to-motion packets, prediction windows), the
objective, the Lightning module and the Lightning-CLI plumbing of ``fit`` / ``validate``."""
