"""Who acts on the tool: the scripted hand, the keyboard, MuJoCo's viewer."""
