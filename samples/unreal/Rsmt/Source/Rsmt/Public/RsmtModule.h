#pragma once

#include "Modules/ModuleManager.h"

/// Loads the rsmt shared library from the plugin's Binaries/ThirdParty folder at startup (it is
/// delay-loaded) and checks its ABI version against the headers.
class FRsmtModule : public IModuleInterface
{
public:
	virtual void StartupModule() override;
	virtual void ShutdownModule() override;
	/// True when the library loaded and its ABI matches rsmt.h.
	static bool IsLibraryReady();

private:
	void* LibraryHandle = nullptr;
};
