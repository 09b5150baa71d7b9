"""companion/estimation"""
