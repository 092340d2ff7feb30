"""The Sawyer pouring demonstrations and the Sawyer URDF (see README.md in this folder)."""
