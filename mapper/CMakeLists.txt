# h3d::mapper: see README.md in this folder (later issues).
