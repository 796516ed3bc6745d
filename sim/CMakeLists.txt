# h3d::sim: see README.md in this folder (later issues).
