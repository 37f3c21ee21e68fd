#pragma once

#include "CoreMinimal.h"
#include "Engine/DeveloperSettings.h"
#include "RsmtSettings.generated.h"

/// Project Settings → Plugins → rsmt.
UCLASS(Config = Game, DefaultConfig, meta = (DisplayName = "rsmt"))
class RSMT_API URsmtSettings : public UDeveloperSettings
{
	GENERATED_BODY()

public:
	/// The .rsmt bundle: relative to the project directory (made absolute when loading), or
	/// absolute. Add its folder to "Additional Non-Asset Directories to Copy" so packaged builds
	/// carry it. Empty: the library's built-in model.
	UPROPERTY(Config, EditAnywhere, Category = "Model")
	FString ModelFile;

	/// How the networks hold their weight matrices (RSMT_WEIGHTS_*): 0 F32 (the reference), 1 F16
	/// (half their memory, a step of few characters about twice as fast; poses within 1 cm of
	/// F32's over 40 frames), 2 BF16.
	UPROPERTY(Config, EditAnywhere, Category = "Model", meta = (ClampMin = 0, ClampMax = 2))
	int32 Weights = 0;

	/// Advance the characters on the task graph's worker threads (a batch job's parts through
	/// ParallelFor); off: in one batch call on the game thread. The poses are the same to the bit.
	UPROPERTY(Config, EditAnywhere, Category = "Stepping")
	bool bParallelStep = true;

	/// The settings' category: "Plugins" (a Config = Game class would otherwise appear under "Game").
	virtual FName GetCategoryName() const override { return FName(TEXT("Plugins")); }

	/// ModelFile as an absolute path (FPaths::ProjectDir() is relative in packaged builds); empty
	/// when ModelFile is.
	FString ModelPath() const;
};
