# placeholder until the firmware lands: nothing to build yet
all:
	@echo "firmware: nothing to build yet"
