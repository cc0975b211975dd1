"""steerguard.adapters"""
