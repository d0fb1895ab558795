"""kinesics.learn"""
