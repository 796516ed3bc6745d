# h3d::validate: see README.md in this folder (later issues).
