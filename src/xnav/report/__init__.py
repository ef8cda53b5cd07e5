"""xnav.report"""
