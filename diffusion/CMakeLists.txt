# h3d::diffusion: see README.md in this folder (later issues).
