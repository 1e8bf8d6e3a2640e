"""Importers and exporters: the project's ``.npz`` motion file, BVH, AMASS."""
