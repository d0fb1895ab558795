"""kinesics.capture"""
