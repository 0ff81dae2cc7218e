"""Time-domain simulation: the MJCF model, the compiled callback, the MuJoCo run."""
import os

# twin never renders with MuJoCo: unless the user chose a GL backend, MuJoCo's import skips
# loading one (glfw and cffi, ~70 ms of every command's start-up)
os.environ.setdefault("MUJOCO_GL", "disable")
