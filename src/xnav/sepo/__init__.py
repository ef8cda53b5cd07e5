"""xnav.sepo"""
