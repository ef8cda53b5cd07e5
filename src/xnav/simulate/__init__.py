"""xnav.simulate"""
