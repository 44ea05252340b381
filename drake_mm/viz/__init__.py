"""Viewing: Meshcat servers and animations, self-contained recordings, top views, the palette."""
