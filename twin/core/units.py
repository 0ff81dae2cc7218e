"""Units at the edges: SI inside, these factors where a name says otherwise."""
import math

RPM = math.pi / 30        # rad/s per rpm
UM = 1e-6                 # m per um
G_MM = 1e-6               # kg m per g mm
MU0 = 4e-7 * math.pi      # vacuum permeability, H/m
