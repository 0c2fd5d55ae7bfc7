"""Compression lab: codec registry, metrics, difference images, rate-distortion."""
