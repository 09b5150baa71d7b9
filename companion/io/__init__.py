"""companion/io"""
