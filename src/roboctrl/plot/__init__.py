"""Figures. Every function takes ``ax=None`` (or ``fig=None``) and returns the figure;
nothing here calls ``plt.show()``."""
