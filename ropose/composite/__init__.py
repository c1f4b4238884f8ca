"""2D compositing of chroma-key renders: keying, background sources and photometric effects."""
