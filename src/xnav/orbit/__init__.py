"""xnav.orbit"""
