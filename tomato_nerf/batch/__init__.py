"""``tomato-nerf batch``: many plants (one manifest row each) through the whole chain, on Ray when installed."""
