"""steerguard.control"""
