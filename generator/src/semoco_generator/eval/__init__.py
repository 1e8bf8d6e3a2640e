"""Evaluation reports: text-to-motion (``evaluate``) and motion prediction (``evaluate-prediction``)."""
