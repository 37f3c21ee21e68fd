#include "RsmtModule.h"

#include "HAL/PlatformProcess.h"
#include "Interfaces/IPluginManager.h"
#include "Misc/Paths.h"
#include "rsmt.h"

DEFINE_LOG_CATEGORY_STATIC(LogRsmt, Log, All);

static bool GRsmtReady = false;

void FRsmtModule::StartupModule()
{
	const FString Base = IPluginManager::Get().FindPlugin(TEXT("Rsmt"))->GetBaseDir();
#if PLATFORM_WINDOWS
	const FString Dir = FPaths::Combine(Base, TEXT("Binaries/ThirdParty/RsmtLibrary/Win64"));
#elif PLATFORM_MAC
	const FString Dir = FPaths::Combine(Base, TEXT("Binaries/ThirdParty/RsmtLibrary/Mac"));
#else
	const FString Dir = FPaths::Combine(Base, TEXT("Binaries/ThirdParty/RsmtLibrary/Linux"));
#endif
	const FString Path = FPaths::Combine(Dir, RSMT_LIBRARY_FILE);
	FPlatformProcess::PushDllDirectory(*Dir);
	LibraryHandle = FPlatformProcess::GetDllHandle(*Path);
	FPlatformProcess::PopDllDirectory(*Dir);
	if (!LibraryHandle)
	{
		UE_LOG(LogRsmt, Error, TEXT("rsmt: cannot load %s (run samples/unreal/stage-plugin.sh)"), *Path);
		return;
	}
	const uint32 Abi = rsmt_abi_version();
	GRsmtReady = (Abi >> 16) == RSMT_ABI_VERSION_MAJOR && (Abi & 0xFFFF) >= RSMT_ABI_VERSION_MINOR;
	if (!GRsmtReady)
	{
		UE_LOG(LogRsmt, Error, TEXT("rsmt: %s has ABI %x, the plugin's headers %x"), *Path, Abi, RSMT_ABI_VERSION);
	}
}

void FRsmtModule::ShutdownModule()
{
	if (GRsmtReady)
	{
		rsmt_destroy_all();
	}
	GRsmtReady = false;
	if (LibraryHandle)
	{
		FPlatformProcess::FreeDllHandle(LibraryHandle);
		LibraryHandle = nullptr;
	}
}

bool FRsmtModule::IsLibraryReady()
{
	return GRsmtReady;
}

IMPLEMENT_MODULE(FRsmtModule, Rsmt)
