"""companion/perception"""
