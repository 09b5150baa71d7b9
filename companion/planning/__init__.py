"""companion/planning"""
