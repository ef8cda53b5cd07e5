"""xnav.orbit.forces"""
