"""companion/control"""
