"""kinesics.audio"""
