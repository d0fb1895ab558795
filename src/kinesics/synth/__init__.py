"""kinesics.synth"""
