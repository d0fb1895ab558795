"""kinesics.runtime"""
