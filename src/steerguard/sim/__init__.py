"""steerguard.sim"""
