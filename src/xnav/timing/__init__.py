"""xnav.timing"""
