"""kinesics.graph"""
