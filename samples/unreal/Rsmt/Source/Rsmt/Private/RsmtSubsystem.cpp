#include "RsmtSubsystem.h"

#include "Misc/Paths.h"
#include "RsmtCharacterComponent.h"
#include "RsmtModule.h"
#include "RsmtSettings.h"

DEFINE_LOG_CATEGORY_STATIC(LogRsmtWorld, Log, All);

bool URsmtSubsystem::DoesSupportWorldType(const EWorldType::Type WorldType) const
{
	return WorldType == EWorldType::Game || WorldType == EWorldType::PIE;
}

void URsmtSubsystem::Initialize(FSubsystemCollectionBase& Collection)
{
	Super::Initialize(Collection);
	if (!FRsmtModule::IsLibraryReady())
	{
		return;
	}
	const URsmtSettings* Settings = GetDefault<URsmtSettings>();
	rsmt::Result<rsmt::Model> Loaded = Settings->ModelFile.IsEmpty()
		? rsmt::Model::load_default(static_cast<uint32_t>(Settings->Weights))
		: rsmt::Model::load(TCHAR_TO_UTF8(*FPaths::Combine(FPaths::ProjectDir(), Settings->ModelFile)),
			  static_cast<uint32_t>(Settings->Weights));
	if (!Loaded)
	{
		UE_LOG(LogRsmtWorld, Error, TEXT("rsmt: cannot load the model %s: %s"), *Settings->ModelFile,
			UTF8_TO_TCHAR(Loaded.error().message().c_str()));
		return;
	}
	Model = MoveTemp(Loaded).value();
	rsmt::Result<rsmt::ModelInfo> Info = Model.info();
	Clock = MakeUnique<rsmt::ue::StepClock>(Info ? Info.value().fps : 30.0f);
	Clock->max_steps = FMath::Max(1, Settings->MaxStepsPerFrame);
}

void URsmtSubsystem::Deinitialize()
{
	for (int32 i = Members.Num() - 1; i >= 0; i--)
	{
		if (Members[i])
		{
			Members[i]->Detach();
		}
	}
	Members.Reset();
	Model.reset();
	Super::Deinitialize();
}

void URsmtSubsystem::Join(URsmtCharacterComponent* Component, const rsmt::Character& Character)
{
	Members.Add(Component);
	Characters.add(Character);
}

void URsmtSubsystem::Leave(URsmtCharacterComponent* Component, rsmt_character Character)
{
	Members.Remove(Component);
	Characters.remove(Character);
}

void URsmtSubsystem::Tick(float DeltaTime)
{
	if (!Clock)
	{
		return;
	}
	const std::vector<rsmt_character> Failed = Characters.step(Clock->tick(DeltaTime));
	for (rsmt_character C : Failed)
	{
		UE_LOG(LogRsmtWorld, Warning, TEXT("rsmt: character %llx did not step"), static_cast<unsigned long long>(C));
	}
}

TStatId URsmtSubsystem::GetStatId() const
{
	RETURN_QUICK_DECLARE_CYCLE_STAT(URsmtSubsystem, STATGROUP_Tickables);
}
