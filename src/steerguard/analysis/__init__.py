"""steerguard.analysis"""
