"""illum-ray: an illum render's samples split into parts, each part a Ray task
that runs the `illum` binary (`illum render SCENE --part K/P -o PART.npz`), and
the parts merged by `illum merge` into the image the one-process render gives,
bit for bit (the repository's README, "Parts and merge")."""

__version__ = "0.1.0"
