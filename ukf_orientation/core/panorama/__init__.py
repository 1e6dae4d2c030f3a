"""Camera model, equirectangular projection, the incremental panorama and its kernel,
frame ↔ orientation pairing, image metrics."""
