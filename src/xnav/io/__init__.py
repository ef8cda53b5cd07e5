"""xnav.io"""
