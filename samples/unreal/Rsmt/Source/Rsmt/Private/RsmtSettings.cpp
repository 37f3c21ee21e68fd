#include "RsmtSettings.h"

#include "Misc/Paths.h"

FString URsmtSettings::ModelPath() const
{
	if (ModelFile.IsEmpty())
	{
		return FString();
	}
	const FString Path = FPaths::IsRelative(ModelFile) ? FPaths::Combine(FPaths::ProjectDir(), ModelFile) : ModelFile;
	return FPaths::ConvertRelativePathToFull(Path);
}
