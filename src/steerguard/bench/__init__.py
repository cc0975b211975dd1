"""steerguard.bench"""
